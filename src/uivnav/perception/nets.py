"""Small, fast U-Nets for monocular depth and OOI segmentation, and their checkpoints.

Both nets take ``float32 (N, 3, H, W)`` RGB in ``[0, 1]`` (normalisation happens inside) and
return ``(N, 1, H, W)`` at the input size: the depth net metres (``sigmoid · max_depth_m``), the
segmentation net one OOI-vs-rest logit (the IR needs only the OOI; obstacles show in depth).

Architecture: a stem conv (stride ``stem_stride``; two stride-2 convs for 4), then
``len(widths)`` levels of ``convs`` 3×3 conv-BN-ReLU blocks, each level after the first entered
by a stride-2 conv; the decoder upsamples (nearest) to each skip's size, concatenates and
convolves; a 1×1 head and a bilinear upsample back to the input size. A checkpoint is a dict
holding the weights and everything needed to rebuild the net (see :func:`save_checkpoint`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from uivnav.errors import UivnavError
from uivnav.perception.ir import DEFAULT_CMAP

KINDS = ("depth", "seg")
FORMAT = "uivnav-perception/1"
INPUT_CONTRACT = "float32 NCHW RGB in [0, 1]"


@dataclass(frozen=True)
class NetConfig:
    """Architecture and I/O of one perception net; defaults are the ``quick`` depth net."""

    kind: str = "depth"
    widths: tuple[int, ...] = (8, 16, 32, 64, 128)
    stem_stride: int = 2
    convs: int = 2
    input_size: tuple[int, int] = (120, 160)  # (H, W)
    max_depth_m: float = 20.0
    mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    std: tuple[float, float, float] = (0.25, 0.25, 0.25)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise UivnavError(f"net kind must be one of {KINDS}, got {self.kind!r}")
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        object.__setattr__(self, "input_size", tuple(int(s) for s in self.input_size))
        if not self.widths or any(w < 1 for w in self.widths) or len(self.widths) > 6:
            raise UivnavError(f"widths must be 1..6 positive channel counts, got {self.widths}")
        if self.stem_stride not in (1, 2, 4):
            raise UivnavError(f"stem_stride must be 1, 2 or 4, got {self.stem_stride}")
        if self.convs not in (1, 2, 3):
            raise UivnavError(f"convs must be 1, 2 or 3, got {self.convs}")
        if len(self.input_size) != 2 or min(self.input_size) < 8:
            raise UivnavError(f"input_size must be (H, W) with both ≥ 8, got {self.input_size}")
        if not self.max_depth_m > 0:
            raise UivnavError(f"max_depth_m must be positive, got {self.max_depth_m}")
        if len(self.mean) != 3 or len(self.std) != 3 or min(self.std) <= 0:
            raise UivnavError(
                f"mean/std must be 3 numbers with std > 0, got {self.mean}, {self.std}"
            )

    def arch(self) -> dict:
        return {"widths": list(self.widths), "stem_stride": self.stem_stride, "convs": self.convs}


PRESETS: dict[str, dict] = {
    # tests: a few hundred parameters
    "tiny": {"widths": (4, 8), "stem_stride": 1, "convs": 1},
    # 2 CPU cores: ≈ 2–3 ms per net per 160×120 frame with ONNX Runtime
    "quick": {"widths": (8, 16, 32, 64, 128), "stem_stride": 2, "convs": 2},
    # a GPU: a classic U-Net width at full resolution
    "paper": {"widths": (32, 64, 128, 256, 512), "stem_stride": 1, "convs": 2},
}


def preset(name: str, kind: str, **overrides) -> NetConfig:
    """The ``tiny``/``quick``/``paper`` net of ``kind`` with optional field overrides."""
    if name not in PRESETS:
        raise UivnavError(f"unknown net preset {name!r}; choose one of {sorted(PRESETS)}")
    return NetConfig(kind=kind, **{**PRESETS[name], **overrides})


def _block(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class UNet(nn.Module):
    """The perception U-Net of a :class:`NetConfig` (depth in metres or an OOI logit)."""

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = config
        w = config.widths
        self.register_buffer("mean", torch.tensor(config.mean).view(1, 3, 1, 1))
        self.register_buffer("inv_std", 1.0 / torch.tensor(config.std).view(1, 3, 1, 1))
        if config.stem_stride == 4:  # two stride-2 convs: a 3×3 kernel at stride 4 skips pixels
            mid = max(w[0] // 2, 4)
            self.stem = nn.Sequential(_block(3, mid, 2), _block(mid, w[0], 2))
        else:
            self.stem = _block(3, w[0], config.stem_stride)
        extra = config.convs - 1
        self.encoder = nn.ModuleList([nn.Sequential(*[_block(w[0], w[0]) for _ in range(extra)])])
        for cin, cout in zip(w[:-1], w[1:], strict=True):
            self.encoder.append(
                nn.Sequential(_block(cin, cout, 2), *[_block(cout, cout) for _ in range(extra)])
            )
        self.decoder = nn.ModuleList()
        for cin, cskip in zip(w[:0:-1], w[-2::-1], strict=True):
            self.decoder.append(
                nn.Sequential(
                    _block(cin + cskip, cskip), *[_block(cskip, cskip) for _ in range(extra)]
                )
            )
        self.head = nn.Conv2d(w[0], 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        x = self.stem((x - self.mean) * self.inv_std)
        skips = []
        for level in self.encoder:
            x = level(x)
            skips.append(x)
        skips.pop()
        for level in self.decoder:
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="nearest")
            x = level(torch.cat([x, skip], dim=1))
        x = self.head(x)
        if self.config.stem_stride > 1:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
        if self.config.kind == "depth":
            x = torch.sigmoid(x.float()) * self.config.max_depth_m
        return x


def build(config: NetConfig, seed: int = 0) -> UNet:
    """A freshly initialised net (same seed → same weights)."""
    gen_state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    try:
        return UNet(config)
    finally:
        torch.random.set_rng_state(gen_state)


@dataclass
class Checkpoint:
    """Everything a perception checkpoint holds besides the weights."""

    config: NetConfig
    ooi: str | None = None
    cmap: str = DEFAULT_CMAP
    train: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)

    def metadata(self) -> dict:
        """JSON-able description (also written into ONNX exports)."""
        c = self.config
        return {
            "format": FORMAT,
            "kind": c.kind,
            "arch": c.arch(),
            "input_size": list(c.input_size),
            "normalisation": {"input": INPUT_CONTRACT, "mean": list(c.mean), "std": list(c.std)},
            "max_depth_m": c.max_depth_m,
            "ooi": self.ooi,
            "cmap": self.cmap,
            "train": self.train,
            "metrics": self.metrics,
        }

    @classmethod
    def from_metadata(cls, meta: dict, source: str) -> Checkpoint:
        try:
            if meta.get("format") != FORMAT:
                raise KeyError("format")
            arch = meta["arch"]
            norm = meta["normalisation"]
            config = NetConfig(
                kind=meta["kind"],
                widths=tuple(arch["widths"]),
                stem_stride=int(arch["stem_stride"]),
                convs=int(arch["convs"]),
                input_size=tuple(meta["input_size"]),
                max_depth_m=float(meta["max_depth_m"]),
                mean=tuple(norm["mean"]),
                std=tuple(norm["std"]),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise UivnavError(f"{source} is not a UIVNav perception checkpoint ({exc!r})") from None
        return cls(
            config,
            meta.get("ooi"),
            meta.get("cmap", DEFAULT_CMAP),
            dict(meta.get("train") or {}),
            dict(meta.get("metrics") or {}),
        )

    def with_metrics(self, metrics: dict) -> Checkpoint:
        return replace(self, metrics={**self.metrics, **metrics})


def atomic_torch_save(obj, path: str | Path) -> Path:
    """``torch.save`` to a temporary file in the same folder, then ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)
    return path


def save_checkpoint(path: str | Path, model: UNet, info: Checkpoint) -> Path:
    """Write a self-describing checkpoint (weights + :meth:`Checkpoint.metadata`) atomically."""
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    return atomic_torch_save({**info.metadata(), "state_dict": state}, path)


def read_checkpoint(path: str | Path) -> dict:
    """The raw checkpoint dict (weights-only unpickling); unreadable files → UivnavError."""
    path = Path(path)
    if not path.is_file():
        raise UivnavError(f"checkpoint {path} does not exist")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt files
        raise UivnavError(f"checkpoint {path} is unreadable ({type(exc).__name__})") from None


def load_checkpoint(path: str | Path, kind: str | None = None) -> tuple[UNet, Checkpoint]:
    """Rebuild a net from its checkpoint (eval mode); ``kind`` checks it is a depth/seg net."""
    raw = read_checkpoint(path)
    if not isinstance(raw, dict) or "state_dict" not in raw:
        raise UivnavError(f"{path} is not a UIVNav perception checkpoint (no state_dict)")
    info = Checkpoint.from_metadata(raw, str(path))
    if kind is not None and info.config.kind != kind:
        raise UivnavError(f"{path} holds a {info.config.kind!r} net, expected a {kind!r} net")
    model = UNet(info.config)
    try:
        model.load_state_dict(raw["state_dict"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise UivnavError(
            f"checkpoint {path}: weights do not match its architecture ({first})"
        ) from None
    return model.eval(), info
