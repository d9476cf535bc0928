"""A preloaded perception split as torch tensors: what the dataset loads and training batches."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from uivnav.errors import UivnavError


@dataclass
class Tensors:
    """A preloaded split: ``rgb`` uint8 (N,3,H,W), ``target`` (N,1,H,W) metres or 0/1 OOI;
    for segmentation optionally ``depth_m`` (N,1,H,W) float16, to score the usable range; for
    depth optionally ``obstacle`` (N,1,H,W) bool, the obstacle pixels (their own loss weight
    and metrics)."""

    rgb: torch.Tensor
    target: torch.Tensor
    sites: list[str] = field(default_factory=list)
    depth_m: torch.Tensor | None = None
    obstacle: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.rgb.ndim != 4 or self.rgb.shape[1] != 3 or self.rgb.dtype != torch.uint8:
            raise UivnavError(f"rgb must be uint8 (N, 3, H, W), got {tuple(self.rgb.shape)}")
        n, _, h, w = self.rgb.shape
        if tuple(self.target.shape) != (n, 1, h, w):
            raise UivnavError(
                f"target shape {tuple(self.target.shape)} does not match rgb {(n, 1, h, w)}"
            )
        if self.obstacle is not None and tuple(self.obstacle.shape) != (n, 1, h, w):
            raise UivnavError(
                f"obstacle shape {tuple(self.obstacle.shape)} does not match rgb {(n, 1, h, w)}"
            )

    def __len__(self) -> int:
        return int(self.rgb.shape[0])

    def batch(self, idx: torch.Tensor, flip: torch.Tensor | None = None, device: str = "cpu"):
        """Rows ``idx`` as ``(x float [0, 1], target float, obstacle bool or None)``, the rows
        where ``flip`` is true mirrored left to right."""
        x = self.rgb[idx].to(device).float().div_(255.0)
        y = self.target[idx].to(device).float()
        obstacle = None if self.obstacle is None else self.obstacle[idx].to(device)
        if flip is not None and bool(flip.any()):
            x[flip] = x[flip].flip(-1)
            y[flip] = y[flip].flip(-1)
            if obstacle is not None:
                obstacle[flip] = obstacle[flip].flip(-1)
        return x, y, obstacle
