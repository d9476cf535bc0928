"""``uivnav bench render``: frames per second of the camera renderer (RGB + depth + seg)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uivnav.bench.timing import time_calls
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.render import Renderer
from uivnav.sim.scenarios import scenario
from uivnav.sim.vehicle import Pose


@dataclass(frozen=True)
class RenderBench:
    """A fixed flight over ``scenario`` at the camera size, with sensor noise."""

    frames: int = 300  # timed frames
    warmup: int = 20  # untimed frames first
    width: int = 160  # frame width, px
    height: int = 120  # frame height, px
    scenario: str = "grid_world"  # the site flown

    def __post_init__(self) -> None:
        if not 10 <= self.frames <= 100000 or self.warmup < 0:
            raise UivnavError(f"frames must be 10..100000 and warmup ≥ 0, got {self.frames}")
        if min(self.width, self.height) < 8:
            raise UivnavError(f"frame size must be ≥ 8 px, got {self.width}×{self.height}")


def flight(site, n: int) -> list[Pose]:
    """``n`` poses crossing the site west to east, weaving and turning the head so the view
    takes in OOI, sand and obstacles (on ``grid_world``: between its obstacles)."""
    poses = []
    for i in range(n):
        t = i / n
        x = 4.0 + (site.width_m - 8.0) * t
        y = site.height_m / 2.0 + 3.0 * math.sin(4 * math.pi * t)
        z = float(site.surface_height(x, y)) + 5.0
        poses.append(Pose(x, y, z, 0.5 * math.sin(6 * math.pi * t), 0.0))
    return poses


def bench_render(cfg: RenderBench) -> dict:
    """``render_fps`` = 1 / median frame time; ``cpu_s_per_frame`` is the process CPU time per
    frame (all threads): close to ``threads / render_fps`` on an idle machine, lower when other
    processes share the cores."""
    import numba

    site = scenario(cfg.scenario)
    renderer = Renderer(site, CameraConfig(width=cfg.width, height=cfg.height), seed=0)
    rng = np.random.default_rng(0)
    timed = time_calls(
        lambda pose: renderer.render(pose, rng), flight(site, cfg.warmup + cfg.frames),
        cfg.frames, cfg.warmup,
    )  # fmt: skip
    return {
        "render_fps": round(1000.0 / float(np.median(timed.wall)), 1),
        "mean_fps": round(1000.0 * cfg.frames / float(np.sum(timed.wall)), 1),
        "width": cfg.width,
        "height": cfg.height,
        "frames": cfg.frames,
        "scenario": cfg.scenario,
        "threads": numba.get_num_threads(),
        "cpu_s_per_frame": round(float(np.mean(timed.cpu)) / 1000.0, 5),
    }
