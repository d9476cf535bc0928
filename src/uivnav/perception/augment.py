"""Photometric augmentation of training batches: another camera's response, drawn per image.

Our renderer has one camera; a real one (or Blender's) differs in white balance, exposure,
gamma, vignetting, focus and noise. :func:`camera_response` draws each of these per image from
a seeded ``torch.Generator`` and applies them to a float batch in [0, 1], so the nets cannot
lean on our renderer's exact brightness and colour (issue: "dark means distant"). Targets are
unchanged: none of these moves a pixel (the horizontal flips of ``Tensors.batch`` are the
geometric part).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from uivnav.errors import UivnavError


@dataclass(frozen=True)
class CameraAugment:
    """Ranges of the drawn camera response (each uniform per image)."""

    white_balance: float = 0.25  # per-channel gain in [1 − wb, 1 + wb]
    exposure_stops: float = 1.0  # gain 2^u, u in [−stops, +stops·0.6]
    gamma: float = 0.4  # exponent e^u, u in [−gamma, gamma]
    vignetting: float = 0.5  # corner darkening up to this share
    blur_p: float = 0.3  # share of images blurred (Gaussian, σ 0.5–1.2 px)
    noise: float = 0.03  # Gaussian noise σ up to this (of full scale)

    def __post_init__(self) -> None:
        for name in ("white_balance", "exposure_stops", "gamma", "vignetting", "blur_p", "noise"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 <= v < float("inf")):
                raise UivnavError(f"augmentation {name} must be a finite number ≥ 0, got {v!r}")
        if self.white_balance >= 1 or self.vignetting >= 1 or self.blur_p > 1:
            raise UivnavError("white_balance and vignetting must be < 1 and blur_p ≤ 1")


def _uniform(gen: torch.Generator, n: int, lo: float, hi: float, *shape: int) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand((n, *shape), generator=gen)


def _blur(x: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Separable Gaussian blur, one σ per image (5-tap kernels)."""
    taps = torch.arange(-2, 3, dtype=torch.float32)
    k = torch.exp(-(taps[None] ** 2) / (2 * sigma[:, None] ** 2))
    k = k / k.sum(1, keepdim=True)  # (n, 5)
    n, c, h, w = x.shape
    flat = x.reshape(1, n * c, h, w)
    kx = k.repeat_interleave(c, 0)[:, None, None, :]
    ky = k.repeat_interleave(c, 0)[:, None, :, None]
    flat = F.conv2d(F.pad(flat, (2, 2, 0, 0), mode="replicate"), kx, groups=n * c)
    flat = F.conv2d(F.pad(flat, (0, 0, 2, 2), mode="replicate"), ky, groups=n * c)
    return flat.reshape(n, c, h, w)


def camera_response(
    x: torch.Tensor, gen: torch.Generator, aug: CameraAugment | None = None
) -> torch.Tensor:
    """``x`` (N, 3, H, W) float in [0, 1] seen through N drawn cameras (same shape, [0, 1])."""
    aug = aug or CameraAugment()
    n, _, h, w = x.shape
    device = x.device
    x = x.detach().float().cpu()
    wb = _uniform(gen, n, 1 - aug.white_balance, 1 + aug.white_balance, 3, 1, 1)
    gain = 2.0 ** _uniform(gen, n, -aug.exposure_stops, 0.6 * aug.exposure_stops, 1, 1, 1)
    gamma = torch.exp(_uniform(gen, n, -aug.gamma, aug.gamma, 1, 1, 1))
    x = (x * wb * gain).clamp(0, 1) ** gamma
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    corner = ((xx**2 + yy**2) / 2)[None, None]
    x = x * (1 - _uniform(gen, n, 0, aug.vignetting, 1, 1, 1) * corner)
    blurred = torch.rand(n, generator=gen) < aug.blur_p
    if bool(blurred.any()):
        sigma = _uniform(gen, int(blurred.sum()), 0.5, 1.2)
        x[blurred] = _blur(x[blurred], sigma)
    sigma = _uniform(gen, n, 0, aug.noise, 1, 1, 1)
    x = x + sigma * torch.randn(x.shape, generator=gen)
    return x.clamp(0, 1).to(device)
