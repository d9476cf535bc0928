"""The one timing loop of the speed benchmarks: wall-clock and process-CPU time per call."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from uivnav.errors import UivnavError
from uivnav.files import write_text


@dataclass(frozen=True)
class Timings:
    """Milliseconds per timed call: ``wall`` (perf_counter) and ``cpu`` (this process, all its
    threads — other processes on a shared machine do not inflate it)."""

    wall: np.ndarray
    cpu: np.ndarray

    def stats(self, prefix: str) -> dict:
        """``PREFIX_ms`` (median), ``_p90_ms``, ``_min_ms``, ``_hz`` (1 / median), ``_cpu_ms``."""
        med = float(np.median(self.wall))
        return {
            f"{prefix}_ms": round(med, 3),
            f"{prefix}_p90_ms": round(float(np.percentile(self.wall, 90)), 3),
            f"{prefix}_min_ms": round(float(self.wall.min()), 3),
            f"{prefix}_hz": round(1000.0 / med, 1),
            f"{prefix}_cpu_ms": round(float(np.median(self.cpu)), 3),
        }


def time_calls(
    fn: Callable,
    inputs: Sequence,
    frames: int,
    warmup: int = 0,
    desc: str = "",
    progress: bool = False,
) -> Timings:
    """Call ``fn(inputs[k % len(inputs)])`` for k = 0 … warmup + frames − 1; time the last
    ``frames`` calls (the first ``warmup`` compile, fill caches and spin up thread pools)."""
    if frames < 1 or warmup < 0 or not inputs:
        raise UivnavError(f"need frames ≥ 1, warmup ≥ 0 and inputs, got {frames}, {warmup}")
    n = len(inputs)
    for k in range(warmup):
        fn(inputs[k % n])
    wall, cpu = np.empty(frames), np.empty(frames)
    for i in tqdm(range(frames), desc=desc, unit="frame", disable=not progress, leave=False):
        x = inputs[(warmup + i) % n]
        t, c = time.perf_counter(), time.process_time()
        fn(x)
        wall[i], cpu[i] = (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3
    return Timings(wall, cpu)


def write_result(result: dict, json_path: str | Path | None) -> dict:
    """Write a benchmark's result as JSON (atomically, creating the folder) when a path is given."""
    if json_path is not None:
        path = Path(json_path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UivnavError(f"cannot write {str(path)!r} ({exc.strerror})") from None
        write_text(path, json.dumps(result, indent=2) + "\n")
    return result
