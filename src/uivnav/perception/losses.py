"""Training losses: berHu for depth (Laina et al. 2016) and the soft Jaccard (IoU) loss for OOI."""

from __future__ import annotations

from collections.abc import Callable

import torch


def berhu_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor | None = None,
    batch_max: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> torch.Tensor:
    """Reverse Huber loss, mean over (valid) pixels.

    ``B(x) = |x|`` for ``|x| ≤ c`` and ``(x² + c²) / (2c)`` beyond, with ``c = 0.2 · max|x|``
    over the batch (Laina et al. 2016); ``c`` is treated as a constant (no gradient).
    ``batch_max`` turns this share's max into the whole batch's (data-parallel training).
    """
    residual = pred - target
    if mask is not None:
        residual = residual[mask]
    if residual.numel() == 0:
        return pred.sum() * 0.0
    abs_r = residual.abs()
    top = abs_r.max().detach()
    c = (0.2 * (top if batch_max is None else batch_max(top))).clamp_min(1e-6)
    quad = (residual * residual + c * c) / (2.0 * c)
    return torch.where(abs_r <= c, abs_r, quad).mean()


def soft_jaccard_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    smooth: float = 1.0,
    batch_sum: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> torch.Tensor:
    """``1 − (Σpt + s) / (Σp + Σt − Σpt + s)`` with ``p = sigmoid(logits)``, over the whole batch.

    ``target`` holds 0/1 (OOI mask) and has the shape of ``logits``; ``s`` is the smoothing term.
    ``batch_sum`` turns this share's sums into the whole batch's (data-parallel training).
    """
    p = torch.sigmoid(logits)
    t = target.to(p.dtype)
    sums = torch.stack([(p * t).sum(), p.sum(), t.sum()])
    inter, p_sum, t_sum = sums if batch_sum is None else batch_sum(sums)
    union = p_sum + t_sum - inter
    return 1.0 - (inter + smooth) / (union + smooth)
