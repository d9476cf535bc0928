"""Training losses: berHu for depth (Laina et al. 2016) and the soft Jaccard (IoU) loss for OOI."""

from __future__ import annotations

from collections.abc import Callable

import torch


def berhu_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor | None = None,
    batch_max: Callable[[torch.Tensor], torch.Tensor] | None = None,
    weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """Reverse Huber loss, mean over (valid) pixels, or weighted mean with ``weight``.

    ``B(x) = |x|`` for ``|x| ≤ c`` and ``(x² + c²) / (2c)`` beyond, with ``c = 0.2 · max|x|``
    over the batch (Laina et al. 2016); ``c`` is treated as a constant (no gradient).
    ``batch_max`` turns this share's max into the whole batch's (data-parallel training).
    ``weight`` (the shape of ``pred``, ≥ 0) counts each pixel that many times.
    """
    residual = pred - target
    if mask is not None:
        residual = residual[mask]
        weight = None if weight is None else weight[mask]
    if residual.numel() == 0:
        return pred.sum() * 0.0
    abs_r = residual.abs()
    top = abs_r.max().detach()
    c = (0.2 * (top if batch_max is None else batch_max(top))).clamp_min(1e-6)
    quad = (residual * residual + c * c) / (2.0 * c)
    loss = torch.where(abs_r <= c, abs_r, quad)
    if weight is None:
        return loss.mean()
    return (loss * weight).sum() / weight.sum().clamp_min(1e-12)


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


def _align_scale_shift(
    pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """Per image, ``s·pred + t`` with (s, t) the least-squares fit to ``target`` on ``mask``
    (MiDaS, Ranftl et al. 2020); images with < 2 valid pixels keep s = 1, t = 0."""
    m = mask.to(pred.dtype)
    n = m.sum((1, 2, 3)).clamp_min(1.0)
    mp = (m * pred).sum((1, 2, 3)) / n
    mt = (m * target).sum((1, 2, 3)) / n
    dp = (pred - mp[:, None, None, None]) * m
    dt = (target - mt[:, None, None, None]) * m
    var = (dp * dp).sum((1, 2, 3))
    ok = (m.sum((1, 2, 3)) >= 2) & (var > 1e-9)
    s = torch.where(ok, (dp * dt).sum((1, 2, 3)) / var.clamp_min(1e-9), torch.ones_like(var))
    t = torch.where(ok, mt - s * mp, torch.zeros_like(mt))
    return s[:, None, None, None] * pred + t[:, None, None, None]


def gradient_matching_loss(
    pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None, scales: int = 4
) -> torch.Tensor:
    """Scale-and-shift-invariant depth loss (MiDaS, Ranftl et al. 2020): per image the
    prediction is aligned to the target by least squares (scale and shift), then the mean
    absolute residual plus the gradient-matching term ``Σ_k mean(|∂x R_k| + |∂y R_k|)`` of
    the residual ``R`` at ``scales`` scales (×2 subsampling). Zero when ``pred = a·target + b``
    (a > 0 or not) on the mask; it rewards depth edges and slopes where the target has them,
    whatever the overall brightness-driven scale. Tensors (N, 1, H, W); ``mask`` bool."""
    if mask is None:
        mask = torch.ones_like(target, dtype=torch.bool)
    if not bool(mask.any()):
        return pred.sum() * 0.0
    residual = (_align_scale_shift(pred, target, mask) - target) * mask
    m = mask.to(pred.dtype)
    loss = residual.abs().sum() / m.sum().clamp_min(1.0)
    for k in range(scales):
        step = 2**k
        r, mk = residual[..., ::step, ::step], m[..., ::step, ::step]
        mx = mk[..., :, 1:] * mk[..., :, :-1]
        my = mk[..., 1:, :] * mk[..., :-1, :]
        gx = (r[..., :, 1:] - r[..., :, :-1]).abs() * mx
        gy = (r[..., 1:, :] - r[..., :-1, :]).abs() * my
        loss = loss + (gx.sum() + gy.sum()) / (mx.sum() + my.sum()).clamp_min(1.0)
    return loss
