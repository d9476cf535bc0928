"""The policy network: a CNN backbone and two 7-way heads (yaw, pitch) on the IR image.

The network takes the IR as it is stored, ``uint8`` RGB ``(N, H, W, 3)``, and normalises it
inside (``x = (pixel / 255 - mean) / std`` per channel), so the ONNX export and every caller
feed raw IR frames and the normalisation lives in one place, recorded in the checkpoint.

Backbones: ``resnet50`` (the paper's), ``resnet18``, ``mobilenet_v3_small`` (torchvision,
random init, nothing downloaded) and ``small_cnn`` (five strided conv layers, the fast
default). The head keeps *where* things are in the frame — left/right decides yaw, near/far
decides pitch — instead of global pooling: a 1×1 conv reduces the feature map to
``head_channels``, which is flattened into one linear layer per axis.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from torch import nn

from uivnav.actions import N_CLASSES, ActionTable
from uivnav.errors import UivnavError
from uivnav.perception.ir import DEFAULT_CMAP

BACKBONES = ("small_cnn", "mobilenet_v3_small", "resnet18", "resnet50")
DEFAULT_BACKBONE = "small_cnn"
CHECKPOINT_KIND = "uivnav-policy"
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class PolicyConfig:
    """Architecture and input of a policy network (everything needed to rebuild it)."""

    backbone: str = DEFAULT_BACKBONE
    height: int = 120
    width: int = 160
    mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    std: tuple[float, float, float] = (0.25, 0.25, 0.25)
    head_channels: int = 32
    dropout: float = 0.2

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise UivnavError(f"unknown policy backbone {self.backbone!r}; choose from {BACKBONES}")
        if not (16 <= self.height <= 1024 and 16 <= self.width <= 1024):
            raise UivnavError(f"policy input must be 16..1024 px, got {self.width}×{self.height}")
        object.__setattr__(self, "mean", tuple(float(v) for v in self.mean))
        object.__setattr__(self, "std", tuple(float(v) for v in self.std))
        if len(self.mean) != 3 or len(self.std) != 3 or min(self.std) <= 0:
            raise UivnavError(f"mean/std need 3 values, std > 0; got {self.mean}, {self.std}")
        if not 1 <= self.head_channels <= 512:
            raise UivnavError(f"head_channels must be in 1..512, got {self.head_channels}")
        if not 0.0 <= self.dropout < 1.0:
            raise UivnavError(f"dropout must be in [0, 1), got {self.dropout}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PolicyConfig:
        return cls(**d)


@dataclass(frozen=True)
class IRSpec:
    """How the IR the policy sees is made (Algorithm 1): colormap and depth scale."""

    cmap: str = DEFAULT_CMAP
    max_depth_m: float = 20.0

    def __post_init__(self) -> None:
        if not self.max_depth_m > 0:
            raise UivnavError(f"IR max_depth_m must be positive, got {self.max_depth_m!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class PolicyMeta:
    """Everything a policy checkpoint (and its ONNX export) carries besides the weights."""

    config: PolicyConfig = field(default_factory=PolicyConfig)
    ir: IRSpec = field(default_factory=IRSpec)
    actions: ActionTable = field(default_factory=ActionTable)
    training: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "kind": CHECKPOINT_KIND,
            "version": CHECKPOINT_VERSION,
            "config": self.config.to_dict(),
            "ir": self.ir.to_dict(),
            "actions": self.actions.to_dict(),
            "classes": {
                "yaw": self.actions.yaw_labels(),
                "pitch": self.actions.pitch_labels(),
            },
            "training": self.training,
            "metrics": self.metrics,
        }

    @classmethod
    def from_dict(cls, d: dict, source: str = "checkpoint") -> PolicyMeta:
        if not isinstance(d, dict) or d.get("kind") != CHECKPOINT_KIND:
            kind = d.get("kind") if isinstance(d, dict) else type(d).__name__
            raise UivnavError(f"{source} is not a UIVNav policy (kind {kind!r})")
        if d.get("version") != CHECKPOINT_VERSION:
            raise UivnavError(f"{source}: unsupported policy format version {d.get('version')!r}")
        try:
            return cls(
                PolicyConfig.from_dict(d["config"]),
                IRSpec(**d["ir"]),
                ActionTable(**d["actions"]),
                dict(d.get("training", {})),
                dict(d.get("metrics", {})),
            )
        except (KeyError, TypeError) as exc:
            raise UivnavError(f"{source}: malformed policy metadata ({exc})") from exc


def _conv(cin: int, cout: int, k: int, s: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, s, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


def _features(backbone: str) -> nn.Module:
    import torchvision

    if backbone == "small_cnn":
        return nn.Sequential(
            _conv(3, 16, 5, 2), _conv(16, 32, 3, 2), _conv(32, 64, 3, 2), _conv(64, 96, 3, 2),
            _conv(96, 128, 3, 1),
        )  # fmt: skip
    if backbone == "mobilenet_v3_small":
        return torchvision.models.mobilenet_v3_small(weights=None).features
    net = getattr(torchvision.models, backbone)(weights=None)
    return nn.Sequential(*list(net.children())[:-2])  # drop avgpool + fc


class PolicyNet(nn.Module):
    """IR ``uint8 (N, H, W, 3)`` → ``(yaw_logits, pitch_logits)``, each ``(N, 7)``."""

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
            fc = self.features(torch.zeros(1, 3, config.height, config.width))
        self.reduce = nn.Sequential(
            nn.Conv2d(fc.shape[1], config.head_channels, 1), nn.ReLU(inplace=True), nn.Flatten(),
            nn.Dropout(config.dropout),
        )  # fmt: skip
        n_flat = config.head_channels * fc.shape[2] * fc.shape[3]
        self.yaw = nn.Linear(n_flat, N_CLASSES)
        self.pitch = nn.Linear(n_flat, N_CLASSES)

    def forward(self, ir: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = ir.permute(0, 3, 1, 2).to(self.scale.dtype) * self.scale + self.shift
        z = self.reduce(self.features(x))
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
