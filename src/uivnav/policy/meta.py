"""Policy metadata without torch: architecture, IR recipe, class table, training record.

Kept apart from :mod:`uivnav.policy.model` so the Navigator and the deployment loop can read a
policy's ONNX metadata with ONNX Runtime alone, without importing torch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from uivnav.actions import N_CLASSES, ActionTable
from uivnav.errors import UivnavError, require_positive
from uivnav.perception.ir import DEFAULT_CMAP

BACKBONES = ("small_cnn", "mobilenet_v3_small", "resnet18", "resnet50")
DEFAULT_BACKBONE = "small_cnn"
CHECKPOINT_KIND = "uivnav-policy"
CHECKPOINT_VERSION = 1
DECISIONS = ("argmax", "expectation")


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
    # the heads also take the vehicle's pitch (its attitude sensor), as a diver feels it: the
    # pitch labels are changes from it, which the IR shows only as the seabed's tilt
    attitude: bool = False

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
        if not isinstance(self.attitude, bool):
            raise UivnavError(f"attitude must be true or false, got {self.attitude!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PolicyConfig:
        return cls(**d)


@dataclass(frozen=True)
class IRSpec:
    """How the IR the policy sees is made (Algorithm 1): colormap and depth scale."""

    cmap: str = DEFAULT_CMAP  # IR colormap
    max_depth_m: float = 20.0  # IR depth scale, m

    def __post_init__(self) -> None:
        require_positive(self.max_depth_m, "IR max_depth_m", "metres")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class DecisionRule:
    """How each head's class probabilities become the class flown (docs/policy.md, "Pitch").

    ``argmax``: the most probable class. ``expectation``: the expected class ``Σ k·p_k``,
    rounded — the angle change that misses the head's belief by the least squared angle. Pitch
    uses ``expectation``: its classes are changes of a held attitude, and the argmax of a broad
    pitch belief is one of the clipped ±15° classes, which overshoots by twice and porpoises.
    """

    yaw: str = "argmax"  # yaw head's rule: argmax | expectation
    pitch: str = "expectation"  # pitch head's rule: argmax | expectation

    def __post_init__(self) -> None:
        for axis in ("yaw", "pitch"):
            if getattr(self, axis) not in DECISIONS:
                raise UivnavError(
                    f"{axis} decision must be one of {DECISIONS}, got {getattr(self, axis)!r}"
                )

    def to_dict(self) -> dict:
        return asdict(self)


def choose_classes(probs: np.ndarray, rule: str) -> np.ndarray:
    """Class probabilities ``(N, 7)`` (or ``(7,)``) → the classes ``rule`` flies."""
    p = np.asarray(probs, dtype=np.float64)
    if rule == "argmax":
        return np.argmax(p, axis=-1)
    expected = p @ np.arange(N_CLASSES) / p.sum(axis=-1)
    return np.clip(np.rint(expected), 0, N_CLASSES - 1).astype(np.int64)


@dataclass
class PolicyMeta:
    """Everything a policy checkpoint (and its ONNX export) carries besides the weights."""

    config: PolicyConfig = field(default_factory=PolicyConfig)
    ir: IRSpec = field(default_factory=IRSpec)
    actions: ActionTable = field(default_factory=ActionTable)
    training: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    decision: DecisionRule = field(default_factory=DecisionRule)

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
            "decision": self.decision.to_dict(),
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
                DecisionRule(**d.get("decision", {})),
            )
        except (KeyError, TypeError) as exc:
            raise UivnavError(f"{source}: malformed policy metadata ({exc})") from exc
