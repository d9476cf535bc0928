"""The policy network: a CNN backbone and two 7-way heads (yaw, pitch) on the IR image.

The network takes the IR as it is stored, ``uint8`` RGB ``(N, H, W, 3)``, and normalises it
inside (``x = (pixel / 255 - mean) / std`` per channel), so the ONNX export and every caller
feed raw IR frames and the normalisation lives in one place, recorded in the checkpoint.

Backbones: ``resnet50`` (the paper's), ``resnet18``, ``mobilenet_v3_small`` (torchvision,
random init, nothing downloaded) and ``small_cnn`` (five strided conv layers, the fast
default). The head keeps *where* things are in the frame — left/right decides yaw, near/far
decides pitch — instead of global pooling: a 1×1 conv reduces the feature map to
``head_channels``, which is flattened into one linear layer per axis. A policy with
``PolicyConfig.attitude`` also gives both layers the vehicle's pitch (radians, scaled by
:data:`PITCH_SCALE_RAD`, through a small ReLU layer of :data:`ATTITUDE_FEATURES`): the pitch
labels are changes from the current pitch.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from uivnav.actions import N_CLASSES
from uivnav.errors import UivnavError
from uivnav.policy.meta import (
    BACKBONES,
    CHECKPOINT_KIND,
    CHECKPOINT_VERSION,
    DEFAULT_BACKBONE,
    IRSpec,
    PolicyConfig,
    PolicyMeta,
)

PITCH_SCALE_RAD = 0.35  # the attitude input is pitch / this (≈ 20°: about ±1 in flight)
ATTITUDE_FEATURES = 16  # features the pitch is spread over, beside the image's thousands

__all__ = [
    "BACKBONES",
    "CHECKPOINT_KIND",
    "CHECKPOINT_VERSION",
    "DEFAULT_BACKBONE",
    "IRSpec",
    "PITCH_SCALE_RAD",
    "PolicyConfig",
    "PolicyMeta",
    "PolicyNet",
    "load_checkpoint",
    "read_checkpoint",
    "save_checkpoint",
]


def _conv(cin: int, cout: int, k: int, s: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, s, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


def _features(backbone: str) -> nn.Module:
    if backbone == "small_cnn":
        return nn.Sequential(
            _conv(3, 16, 5, 2), _conv(16, 32, 3, 2), _conv(32, 64, 3, 2), _conv(64, 96, 3, 2),
            _conv(96, 128, 3, 1),
        )  # fmt: skip
    import torchvision  # slow to import: only for the torchvision backbones

    if backbone == "mobilenet_v3_small":
        return torchvision.models.mobilenet_v3_small(weights=None).features
    net = getattr(torchvision.models, backbone)(weights=None)
    return nn.Sequential(*list(net.children())[:-2])  # drop avgpool + fc


class PolicyNet(nn.Module):
    """IR ``uint8 (N, H, W, 3)`` (and, with ``config.attitude``, the pitch ``(N, 1)`` in
    radians; level when not given) → ``(yaw_logits, pitch_logits)``, each ``(N, 7)``."""

    def __init__(self, config: PolicyConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or PolicyConfig()
        std = torch.tensor(config.std).view(1, 3, 1, 1)
        self.register_buffer("scale", 1.0 / (255.0 * std), persistent=False)
        self.register_buffer(
            "shift", -torch.tensor(config.mean).view(1, 3, 1, 1) / std, persistent=False
        )
        self.features = _features(config.backbone)
        with torch.no_grad():
            fc = self.features.eval()(torch.zeros(1, 3, config.height, config.width))
        self.features.train()
        self.reduce = nn.Sequential(
            nn.Conv2d(fc.shape[1], config.head_channels, 1), nn.ReLU(inplace=True), nn.Flatten(),
            nn.Dropout(config.dropout),
        )  # fmt: skip
        n_flat = config.head_channels * fc.shape[2] * fc.shape[3]
        if config.attitude:
            self.attitude = nn.Sequential(nn.Linear(1, ATTITUDE_FEATURES), nn.ReLU())
            n_flat += ATTITUDE_FEATURES
        self.yaw = nn.Linear(n_flat, N_CLASSES)
        self.pitch = nn.Linear(n_flat, N_CLASSES)

    def forward(
        self, ir: torch.Tensor, pitch: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x = ir.permute(0, 3, 1, 2).to(self.scale.dtype) * self.scale + self.shift
        z = self.reduce(self.features(x))
        if self.config.attitude:
            if pitch is None:
                pitch = torch.zeros(len(z), 1, dtype=z.dtype, device=z.device)
            scaled = pitch.reshape(-1, 1).to(z.dtype) / PITCH_SCALE_RAD
            z = torch.cat([z, self.attitude(scaled)], dim=1)
        return self.yaw(z), self.pitch(z)


def save_checkpoint(path: str | Path, model: PolicyNet, meta: PolicyMeta, **extra) -> Path:
    """Write weights + metadata (+ e.g. optimizer state for resuming) atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    payload = {"meta": meta.to_dict(), "state_dict": state, **extra}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path) -> dict:
    """The raw checkpoint dict, after checking it is a policy checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise UivnavError(f"policy checkpoint {str(path)!r} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise UivnavError(f"{str(path)!r} is not a readable torch checkpoint ({exc})") from exc
    meta = payload.get("meta") if isinstance(payload, dict) else None
    PolicyMeta.from_dict(meta if meta is not None else {}, source=repr(str(path)))
    if "state_dict" not in payload:
        raise UivnavError(f"policy checkpoint {str(path)!r} has no weights")
    return payload


def load_checkpoint(path: str | Path) -> tuple[PolicyNet, PolicyMeta]:
    """Rebuild the network from a checkpoint alone (eval mode, CPU)."""
    payload = read_checkpoint(path)
    meta = PolicyMeta.from_dict(payload["meta"], source=repr(str(path)))
    model = PolicyNet(meta.config)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise UivnavError(f"policy checkpoint {str(path)!r}: weights do not fit ({exc})") from exc
    return model.eval(), meta
