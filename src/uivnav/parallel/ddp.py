"""Data-parallel training under ``torchrun`` (DistributedDataParallel; gloo on CPU, NCCL on CUDA).

Every process (rank) computes its share of each global batch and DDP averages the gradients,
so N processes take the optimiser steps one process takes on the same global batches:

* the global batch is the one a single process draws (same seeded order); rank ``r`` takes its
  rows ``r, r + N, …`` (:meth:`Dist.rows`) and scales its loss by its share
  (:meth:`Dist.share`), so the averaged gradient is the global batch's (DistributedSampler
  would shard the epoch instead, and pad it, which changes every batch);
* what a batch statistic needs is summed over the ranks: batch norm (CUDA: torch's
  SyncBatchNorm; CPU, where that does not run: :class:`GlobalBatchNorm2d`), berHu's threshold,
  the soft-Jaccard sums; dropout draws the global batch's mask and keeps its rows
  (:class:`GlobalDropout`);
* rank 0 alone writes checkpoints and reports; the others wait at :meth:`Dist.barrier`, so a
  resumed run reads complete files.

What is left differs by float rounding (sums in another order). docs/scale-out.md says how to
launch it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.distributed as dist
from torch import nn


def is_main_process() -> bool:
    """True unless this is a ``torchrun`` process of rank > 0."""
    return int(os.environ.get("RANK", "0")) == 0


@dataclass
class Dist:
    """This process's place in the training job (one process: rank 0 of 1)."""

    rank: int = 0
    world: int = 1
    device: str = "cpu"
    group: Any = None  # the group of the collectives inside forward and backward
    n_global: int = field(default=0, repr=False)  # size of the global batch in flight

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1

    def batches(self, n: int, batch_size: int) -> range:
        """Start indices of the global batches of an epoch of ``n`` samples; with several
        processes a last batch with fewer samples than processes is dropped (every process
        must take part in every step)."""
        last = n if not self.active or n % batch_size >= self.world else n - n % batch_size
        return range(0, last, batch_size)

    def rows(self, idx: torch.Tensor) -> torch.Tensor:
        """This rank's rows of the global batch ``idx`` (remembered for the statistics)."""
        self.n_global = len(idx)
        return idx[self.rank :: self.world]

    def share(self, n_local: int) -> float:
        """The factor that makes the ranks' averaged batch-mean gradients the global one."""
        return n_local * self.world / self.n_global if self.active else 1.0

    def all_sum(self, t: torch.Tensor) -> torch.Tensor:
        """``t`` summed over the ranks, with gradients flowing back to every rank's share."""
        return _AllSum.apply(t, self.group) if self.active else t

    def max(self, t: torch.Tensor) -> torch.Tensor:
        """The largest ``t`` over the ranks (no gradient)."""
        if not self.active:
            return t.detach()
        t = t.detach().clone()
        dist.all_reduce(t, op=dist.ReduceOp.MAX, group=self.group)
        return t

    def mean_value(self, t: torch.Tensor) -> float:
        """The mean over the ranks of a scalar: the global batch's loss from the scaled ones."""
        if not self.active:
            return float(t.detach())
        v = t.detach().double().reshape(1).clone()
        dist.all_reduce(v, group=self.group)
        return float(v) / self.world

    def barrier(self) -> None:
        if self.active:
            dist.barrier()

    def wrap(self, model: nn.Module) -> nn.Module:
        """``model`` made data-parallel (returned as it is for one process); the parameters
        stay ``model``'s, so it is what gets saved."""
        if not self.active:
            return model
        cuda = self.device.startswith("cuda")
        for m in model.modules():
            if type(m) is nn.BatchNorm2d and not cuda:
                m.__class__ = GlobalBatchNorm2d
            elif type(m) is nn.Dropout:
                m.__class__ = GlobalDropout
            if isinstance(m, GlobalBatchNorm2d | GlobalDropout):
                m.dist = self
        if cuda:
            model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
            device_ids = [torch.device(self.device)]
            return nn.parallel.DistributedDataParallel(model, device_ids=device_ids)
        return nn.parallel.DistributedDataParallel(model)


def setup(device: str = "cpu") -> Dist:
    """Join the ``torchrun`` job (``WORLD_SIZE`` > 1) with gloo (CPU) or NCCL (CUDA, one GPU a
    process: ``cuda:LOCAL_RANK``); one process when not under ``torchrun``."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist(device=device)
    cuda = device.startswith("cuda")
    if cuda:
        device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    # a group of its own for the statistics, apart from DDP's gradient buckets
    return Dist(dist.get_rank(), dist.get_world_size(), device, dist.new_group())


class GlobalBatchNorm2d(nn.BatchNorm2d):
    """Batch norm whose training statistics are the global batch's (summed over the ranks in
    float64). Same parameters and buffers as :class:`torch.nn.BatchNorm2d`; evaluation and a
    single process use the plain one."""

    dist: Dist

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and self.dist.active):
            return super().forward(x)
        c = x.shape[1]
        xd = x.double()
        count = torch.tensor([x.numel() / c], dtype=torch.float64, device=x.device)
        stats = self.dist.all_sum(torch.cat([xd.sum((0, 2, 3)), (xd * xd).sum((0, 2, 3)), count]))
        n = stats[-1]
        mean = stats[:c] / n
        var = (stats[c : 2 * c] / n - mean * mean).clamp_min(0)
        with torch.no_grad():
            self.num_batches_tracked.add_(1)
            m = self.momentum if self.momentum is not None else 1 / float(self.num_batches_tracked)
            self.running_mean.mul_(1 - m).add_(m * mean.to(x.dtype))
            self.running_var.mul_(1 - m).add_(m * (var * n / (n - 1).clamp_min(1)).to(x.dtype))
        scale = (torch.rsqrt(var + self.eps).to(x.dtype) * self.weight).view(1, c, 1, 1)
        return (x - mean.to(x.dtype).view(1, c, 1, 1)) * scale + self.bias.view(1, c, 1, 1)


class GlobalDropout(nn.Dropout):
    """Dropout that draws the mask of the whole global batch (as one process does, from the same
    generator state) and applies this rank's rows of it."""

    dist: Dist

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and self.dist.active and 0 < self.p < 1):
            return super().forward(x)
        shape = (self.dist.n_global, *x.shape[1:])
        keep = torch.empty(shape, dtype=x.dtype, device=x.device).bernoulli_(1 - self.p)
        return x * keep.div_(1 - self.p)[self.dist.rank :: self.dist.world]


class _AllSum(torch.autograd.Function):
    """Sum over the ranks; the gradient of each rank's share is the sum of the ranks' gradients
    of the total (every rank's loss depends on every share through the total)."""

    @staticmethod
    def forward(ctx, t: torch.Tensor, group) -> torch.Tensor:
        ctx.group = group
        out = t.clone()
        dist.all_reduce(out, group=group)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        grad = grad.clone()
        dist.all_reduce(grad, group=ctx.group)
        return grad, None
