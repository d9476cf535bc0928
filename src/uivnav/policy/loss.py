"""The paper's policy loss: λ·CCE(hard target) + (1 − λ)·KL(smoothed target ‖ prediction).

One term per axis (yaw, pitch), summed, so a wrong yaw never penalises a right pitch.

Label smoothing respects the order of the classes (they are angles, 5° apart): the smoothed
target of class ``c`` is a discretised Gaussian over the 7 classes,
``s_k ∝ exp(−(k − c)² / (2σ²))``, truncated to 0..6 and renormalised. With the default
``σ = 0.6`` class the true class keeps 0.67 of the mass and each neighbour gets 0.17 (0.003 two
classes away): a 5° miss is cheap, a 15° miss is not. ``σ = 0`` is no smoothing (one-hot).

Gradient (per axis, w.r.t. the logits, batch mean aside): ``p − (λ·y + (1 − λ)·s)``, where
``y`` is the one-hot target and ``s`` the smoothed one. The loss is therefore stationary where
the prediction equals the *combined* target ``λ·y + (1 − λ)·s`` — not at ``s`` itself, where
only the KL term is zero and flat.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F

from uivnav.actions import N_CLASSES
from uivnav.errors import UivnavError


@dataclass(frozen=True)
class LossConfig:
    """``lam``: weight of the hard-target CCE (paper: 0.1); ``sigma``: smoothing width, classes."""

    lam: float = 0.1  # weight of the hard-target CCE (paper: 0.1)
    sigma: float = 0.6  # label smoothing width, classes

    def __post_init__(self) -> None:
        if not 0.0 <= self.lam <= 1.0:
            raise UivnavError(f"loss lam must be in [0, 1], got {self.lam!r}")
        if not 0.0 <= self.sigma <= 10.0:
            raise UivnavError(
                f"label smoothing sigma must be in [0, 10] classes, got {self.sigma!r}"
            )

    def to_dict(self) -> dict:
        return asdict(self)


def smooth_targets(target: torch.Tensor, sigma: float, n_classes: int = N_CLASSES) -> torch.Tensor:
    """Discretised-Gaussian label smoothing: ``(N,)`` class ids → ``(N, n_classes)`` rows."""
    k = torch.arange(n_classes, device=target.device, dtype=torch.float32)
    if sigma == 0:
        return F.one_hot(target.long(), n_classes).float()
    w = torch.exp(-((k[None, :] - target[:, None].float()) ** 2) / (2.0 * sigma**2))
    return w / w.sum(dim=1, keepdim=True)


def axis_loss(logits: torch.Tensor, target: torch.Tensor, config: LossConfig) -> torch.Tensor:
    """λ·CCE(one-hot) + (1 − λ)·KL(smoothed ‖ softmax(logits)) for one axis, batch mean."""
    logp = F.log_softmax(logits.float(), dim=1)
    cce = F.nll_loss(logp, target.long())
    s = smooth_targets(target, config.sigma, logits.shape[1])
    kl = F.kl_div(logp, s, reduction="batchmean")  # Σ s·(log s − log p), 0·log 0 = 0
    return config.lam * cce + (1.0 - config.lam) * kl


def policy_loss(
    yaw_logits: torch.Tensor,
    pitch_logits: torch.Tensor,
    yaw: torch.Tensor,
    pitch: torch.Tensor,
    config: LossConfig = LossConfig(),
) -> torch.Tensor:
    """The training loss: the yaw term plus the pitch term."""
    return axis_loss(yaw_logits, yaw, config) + axis_loss(pitch_logits, pitch, config)
