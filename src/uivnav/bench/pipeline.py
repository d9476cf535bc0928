"""``uivnav bench pipeline``: latency of the whole Navigator, RGB → depth + seg → IR → policy →
action, per policy backbone."""

from __future__ import annotations

import os
import platform
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uivnav.bench.timing import time_calls
from uivnav.errors import TORCH_SEED_MAX, UivnavError, require_seed
from uivnav.perception.infer import Perception
from uivnav.policy.meta import BACKBONES, DEFAULT_BACKBONE
from uivnav.policy.navigator import MANIFEST, MODELS_DIR, Navigator
from uivnav.policy.onnx_policy import PolicySession

TARGET = {"hz": 30.0, "p90_ms": 33.0}


@dataclass(frozen=True)
class PipelineBench:
    """Time RGB → depth + seg → IR → policy → action per frame.

    ``backbones``: ``"default"`` means the shipped policy when ``models/manifest.json`` exists,
    else a random-init :data:`~uivnav.policy.model.DEFAULT_BACKBONE` (speed does not depend
    on the weights); other names are random-init policies of that backbone (made with torch:
    the ``train`` extra). Perception is the shipped nets, else random-init ``perception_preset``
    nets. Each stage reports the median and p90 wall-clock latency, the rate, and ``*_cpu_ms``,
    the median CPU time of this process per frame (all its threads).
    """

    # default, small_cnn, mobilenet_v3_small, resnet18, resnet50
    backbones: tuple[str, ...] = ("default", "resnet50")
    frames: int = 200  # timed frames
    warmup: int = 20  # untimed frames first
    threads: int = 1  # ONNX Runtime threads per model
    width: int = 160  # frame width, px
    height: int = 120  # frame height, px
    # size of the random-init perception nets (without shipped models)
    perception_preset: str = "quick"
    seed: int = 0  # frame and initialisation seed
    models_dir: str = str(MODELS_DIR)  # the shipped models
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        require_seed(self.seed, top=TORCH_SEED_MAX)
        bad = [b for b in self.backbones if b not in ("default", *BACKBONES)]
        if bad or not self.backbones:
            raise UivnavError(f"unknown backbone(s) {bad}; choose from {('default', *BACKBONES)}")
        if not 1 <= self.frames <= 100000 or not 0 <= self.warmup <= 10000:
            raise UivnavError(
                f"frames must be ≥ 1 and warmup ≥ 0, got {self.frames}, {self.warmup}"
            )
        if not 1 <= self.threads <= 256:
            raise UivnavError(f"threads must be in 1..256, got {self.threads}")


def _stats(timed, prefix: str) -> dict:
    return {k: v for k, v in timed.stats(prefix).items() if not k.endswith("_min_ms")}


def _random_policy(backbone: str, cfg: PipelineBench, folder: Path) -> Path:
    """A random-init policy of ``backbone`` exported to ONNX (needs torch)."""
    import torch

    from uivnav.policy.model import PolicyConfig, PolicyMeta, PolicyNet
    from uivnav.policy.onnx_policy import export_onnx

    torch.manual_seed(cfg.seed)
    model = PolicyNet(PolicyConfig(backbone, cfg.height, cfg.width)).eval()
    return export_onnx(model, PolicyMeta(model.config), folder / f"{backbone}.onnx")


def bench_pipeline(cfg: PipelineBench) -> dict:
    """Median / p90 latency and rate of the whole pipeline for each backbone (see the class)."""
    shipped = (Path(cfg.models_dir) / MANIFEST).is_file()
    rng = np.random.default_rng(cfg.seed)
    frames = [rng.integers(0, 256, (cfg.height, cfg.width, 3), np.uint8) for _ in range(8)]
    if shipped:
        default_nav = Navigator.default(threads=cfg.threads, models_dir=cfg.models_dir)
        perception = default_nav.perception
    else:
        size = (cfg.height, cfg.width)
        perception = Perception.random_init(cfg.perception_preset, size, cfg.seed, cfg.threads)
    result: dict = {
        "frame": f"{cfg.width}x{cfg.height} RGB uint8 (random pixels)",
        "threads": cfg.threads,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "onnxruntime_threads": cfg.threads,
        "frames": cfg.frames,
        "load_average_1m": round(os.getloadavg()[0], 2),
        "perception": perception.describe(),
        "weights": "shipped models" if shipped else "random-init (no shipped models)",
        "target": TARGET,
        "by_backbone": {},
    }

    def timed(fn, inputs, desc):
        return time_calls(fn, inputs, cfg.frames, cfg.warmup, desc, cfg.progress)

    result |= _stats(timed(perception.predict, frames, "perception"), "perception")
    with tempfile.TemporaryDirectory() as tmp:
        for name in dict.fromkeys(cfg.backbones):
            if name == "default" and shipped:
                nav, backbone = default_nav, default_nav.policy.meta.config.backbone
            else:
                backbone = DEFAULT_BACKBONE if name == "default" else name
                path = _random_policy(backbone, cfg, Path(tmp))
                nav = Navigator(perception, PolicySession(path, threads=cfg.threads))
            irs = [nav._ir(*perception.predict(f)) for f in frames]
            pol = timed(nav.policy.probs, irs, backbone)
            whole = timed(nav.act, frames, "pipeline")
            if nav.bad_frames:
                raise UivnavError(f"benchmark frames were rejected: {nav.last_warning}")
            entry = {"backbone": backbone, **_stats(whole, "pipeline"), **_stats(pol, "policy")}
            fast = entry["pipeline_hz"] >= TARGET["hz"]
            entry["meets_target"] = fast and entry["pipeline_p90_ms"] <= TARGET["p90_ms"]
            result["by_backbone"][backbone] = entry
            if name == "default":
                result |= {"default_backbone": backbone} | {
                    k: v
                    for k, v in entry.items()
                    if k.startswith("pipeline") or k == "meets_target"
                }
    return result
