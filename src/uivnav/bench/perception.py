"""``uivnav bench perception``: milliseconds per frame of depth + seg (ONNX Runtime) and the IR."""

from __future__ import annotations

import importlib.util
import os
import platform
from dataclasses import dataclass

import numpy as np

from uivnav.bench.timing import time_calls
from uivnav.errors import TORCH_SEED_MAX, UivnavError, require_seed
from uivnav.perception.infer import Perception
from uivnav.perception.ir import segdepth

BUDGET_MS = {"perception": 10.0, "ir": 1.0}


@dataclass(frozen=True)
class PerceptionBench:
    """Time depth + seg and the IR on random 8-bit frames, after a warm-up."""

    depth_model: str | None = None  # None (with seg_model None): random-init nets of ``preset``
    seg_model: str | None = None  # segmentation net (.pt/.onnx); None: random-init nets of preset
    preset: str = "quick"  # size of the random-init nets
    width: int = 160  # frame width, px
    height: int = 120  # frame height, px
    frames: int = 200  # timed frames
    warmup: int = 20  # untimed frames first
    threads: int = 2  # ONNX Runtime intra-op threads
    seed: int = 0  # frame and initialisation seed
    torch_baseline: bool = True  # also time eager torch (our nets only, when torch is installed)

    def __post_init__(self) -> None:
        require_seed(self.seed, top=TORCH_SEED_MAX)
        if (self.depth_model is None) != (self.seg_model is None):
            raise UivnavError("give both --depth-model and --seg-model, or neither")
        if self.frames < 5 or self.warmup < 0:
            raise UivnavError(
                f"frames must be ≥ 5 and warmup ≥ 0, got {self.frames}, {self.warmup}"
            )
        if min(self.width, self.height) < 8:
            raise UivnavError(f"frame size must be ≥ 8 px, got {self.width}×{self.height}")


def bench_perception(cfg: PerceptionBench) -> dict:
    """Median / p90 / min milliseconds of perception (depth + seg), of each net, of the IR and
    of both together."""
    import onnxruntime as ort

    load_before = os.getloadavg()[0]
    size = (cfg.height, cfg.width)
    if cfg.depth_model is None:
        perc = Perception.random_init(cfg.preset, size, cfg.seed, cfg.threads)
        weights = "random-init"
    else:
        perc = Perception.load(cfg.depth_model, cfg.seg_model, threads=cfg.threads)
        weights = {"depth": cfg.depth_model, "seg": cfg.seg_model}
    rng = np.random.default_rng(cfg.seed)
    frames = list(rng.integers(0, 256, (8, *size, 3), dtype=np.uint8))
    n = cfg.frames

    def ir(pair):
        return segdepth(pair[0], pair[1], perc.max_depth_m, perc.cmap)

    perception = time_calls(perc.predict, frames, n, cfg.warmup).stats("perception")
    depth = time_calls(lambda rgb: perc._depth(rgb, size), frames, n).stats("depth")
    seg = time_calls(lambda rgb: perc._seg(rgb, size), frames, n).stats("seg")
    irs = time_calls(ir, [perc.predict(f) for f in frames], n).stats("ir")
    both = time_calls(lambda rgb: ir(perc.predict(rgb)), frames, n).stats("perception_ir")
    result = {
        **perception,
        "depth_ms": depth["depth_ms"],
        "seg_ms": seg["seg_ms"],
        "ir_ms": irs["ir_ms"],
        "ir_p90_ms": irs["ir_p90_ms"],
        "perception_ir_ms": both["perception_ir_ms"],
        "budget_ms": BUDGET_MS,
        "within_budget": perception["perception_ms"] <= BUDGET_MS["perception"]
        and irs["ir_ms"] <= BUDGET_MS["ir"],
        "frame": [cfg.width, cfg.height],
        "frames_timed": n,
        "weights": weights,
        "preset": cfg.preset if cfg.depth_model is None else None,
        "runtime": f"onnxruntime {ort.__version__} CPU, intra_op_num_threads={cfg.threads}",
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_avg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
    }
    if cfg.torch_baseline and importlib.util.find_spec("torch") is not None:
        eager = _torch_eager_ms(cfg, frames)
        if eager is not None:
            result["torch_eager_ms"] = eager
    return result


def _torch_eager_ms(cfg: PerceptionBench, frames: list[np.ndarray]) -> float | None:
    """Median ms of depth + seg in eager torch (batch 1, same threads); None for foreign models."""
    import torch

    from uivnav.perception.nets import build, load_checkpoint, preset

    if cfg.depth_model is None:
        size = (cfg.height, cfg.width)
        roles = ("depth", "seg")
        nets = [build(preset(cfg.preset, k, input_size=size), cfg.seed).eval() for k in roles]
    elif all(str(p).endswith(".pt") for p in (cfg.depth_model, cfg.seg_model)):
        nets = [
            load_checkpoint(cfg.depth_model, "depth")[0],
            load_checkpoint(cfg.seg_model, "seg")[0],
        ]
    else:
        return None
    tensors = [torch.from_numpy(f).permute(2, 0, 1)[None].float() / 255 for f in frames]
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        with torch.inference_mode():
            timed = time_calls(lambda x: [net(x) for net in nets], tensors, cfg.frames, cfg.warmup)
    finally:
        torch.set_num_threads(threads)
    return timed.stats("torch")["torch_ms"]
