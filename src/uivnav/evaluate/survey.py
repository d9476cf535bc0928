"""``uivnav survey``: fly one controller over one site; write its map, metrics and a video.

Outputs in ``out``: ``trajectory.png`` (the path over the top-down map), ``metrics.json`` and,
with ``video``, an animation (GIF, or MP4 through OpenCV) showing side by side the camera frame,
the IR the controller acted on (the trained nets' IR for ``uivnav``, the ground-truth IR for
every other method) and the top-down map with the trajectory so far.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from uivnav.errors import UivnavError
from uivnav.files import save_png, write_text
from uivnav.sim.camera import CameraConfig
from uivnav.sim.world import SiteMap, load_site

VIDEO_SUFFIXES = (".gif", ".mp4")
PANEL_HEIGHT = 240


@dataclass(frozen=True)
class SurveyConfig:
    """One survey: ``scenario`` or ``world`` (a site-map YAML), a controller name, outputs."""

    scenario: str | None = "e_shape"
    world: str | None = None
    controller: str = "random"
    out: str = "runs/survey"
    seed: int = 0
    budget_m: float | None = None
    video: str | None = None
    fps: int = 8
    models_dir: str | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        if self.video is not None and Path(self.video).suffix.lower() not in VIDEO_SUFFIXES:
            raise UivnavError(f"video must end in one of {VIDEO_SUFFIXES}, got {self.video!r}")
        if self.budget_m is not None and not self.budget_m > 0:
            raise UivnavError(f"budget must be positive, got {self.budget_m!r}")
        if not 1 <= self.fps <= 60:
            raise UivnavError(f"fps must be in 1..60, got {self.fps}")


def _site(cfg: SurveyConfig) -> SiteMap:
    if cfg.world:
        return load_site(cfg.world)
    from uivnav.sim.scenarios import scenario

    return scenario(cfg.scenario or "e_shape")


def survey(cfg: SurveyConfig) -> dict:
    """Fly the survey and write its outputs; returns the metrics."""
    from uivnav.evaluate.benchmark import (
        METHODS,
        MethodContext,
        available_methods,
        default_budget_m,
    )
    from uivnav.evaluate.plots import site_image
    from uivnav.sim.rollout import fly
    from uivnav.sim.vehicle import VehicleConfig

    site = _site(cfg)
    if cfg.controller not in METHODS:
        raise UivnavError(
            f"unknown controller {cfg.controller!r}; available: {', '.join(available_methods())}"
        )
    spec = METHODS[cfg.controller]
    why = spec.unavailable(cfg.models_dir)
    if why:
        raise UivnavError(f"controller {cfg.controller!r} cannot fly: {why}")
    out = Path(cfg.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UivnavError(f"cannot create output folder {str(out)!r} ({exc.strerror})") from None
    camera, vehicle = CameraConfig(), VehicleConfig()
    ctx = MethodContext(site, camera, vehicle, cfg.seed, cfg.models_dir)
    controller = spec.build(ctx)
    budget = cfg.budget_m or (default_budget_m(site) if spec.uses_budget else None)
    run = fly(
        site, controller, camera=camera, vehicle=vehicle, budget_m=budget, seed=cfg.seed,
        record_frames=cfg.video is not None,
    )  # fmt: skip
    topdown = site_image(site)
    metrics = {**run.metrics, "termination": run.termination, "site": site.name,
               "controller": cfg.controller, "seed": cfg.seed, "budget_m": budget}  # fmt: skip
    save_png(_map_with_path(topdown, site, run.path, run.poses[-1]), out / "trajectory.png")
    write_text(out / "metrics.json", json.dumps(metrics, indent=2))
    if cfg.video:
        try:
            write_video(Path(cfg.video), run, site, topdown, controller, camera.max_range_m,
                        cfg.fps, cfg.progress)  # fmt: skip
        except OSError as exc:
            raise UivnavError(f"cannot write the video {cfg.video!r} ({exc.strerror})") from None
    return metrics


def _to_px(site: SiteMap, img_shape, xy: np.ndarray) -> list[tuple[float, float]]:
    sx = img_shape[1] / site.width_m
    sy = img_shape[0] / site.height_m
    return [(float(x * sx), float((site.height_m - y) * sy)) for x, y in xy]


def _map_with_path(topdown: np.ndarray, site: SiteMap, path: np.ndarray, pose) -> np.ndarray:
    """The top-down map with the ground track so far and the vehicle's heading."""
    img = Image.fromarray(topdown)
    draw = ImageDraw.Draw(img)
    pts = _to_px(site, topdown.shape, path[:, :2])
    if len(pts) > 1:
        draw.line(pts, fill=(255, 230, 0), width=max(2, topdown.shape[1] // 200))
    x, y, heading = float(pose[0]), float(pose[1]), float(pose[3])
    (px, py), (hx, hy) = _to_px(
        site,
        topdown.shape,
        np.array([[x, y], [x + 2.0 * np.cos(heading), y + 2.0 * np.sin(heading)]]),
    )
    r = max(3, topdown.shape[1] // 120)
    draw.ellipse((px - r, py - r, px + r, py + r), fill=(255, 60, 40))
    draw.line([(px, py), (hx, hy)], fill=(255, 60, 40), width=2)
    s = site.start
    ((sx, sy),) = _to_px(site, topdown.shape, np.array([[s.x_m, s.y_m]]))
    draw.rectangle((sx - r, sy - r, sx + r, sy + r), outline=(255, 255, 255), width=2)
    return np.asarray(img)


def _ir_of(frame, controller, max_depth_m: float) -> np.ndarray:
    """The IR the controller saw: the Navigator's own, else the ground truth's."""
    from uivnav.perception.ir import segdepth
    from uivnav.policy.navigator import BadFrame

    navigator = getattr(controller, "navigator", None)
    if navigator is not None:
        try:
            return navigator.ir_for(frame.rgb, (frame.depth, frame.seg))
        except BadFrame:  # a frame the Navigator held course on: show the ground truth
            pass
    return segdepth(frame.depth, frame.seg, max_depth_m)


def _fit(img: np.ndarray, height: int) -> np.ndarray:
    w = round(img.shape[1] * height / img.shape[0])
    return np.asarray(Image.fromarray(img).resize((w, height), Image.Resampling.NEAREST))


def video_frames(
    run, site: SiteMap, topdown: np.ndarray, controller, max_depth_m: float, progress: bool = True
):
    """Panels (camera | IR | map so far), one per control step."""
    from tqdm import tqdm

    small_map = _fit(topdown, PANEL_HEIGHT)
    for i, frame in enumerate(tqdm(run.frames, desc="video", disable=not progress)):
        track = run.poses[: i + 1, :3]
        panel = [
            _fit(frame.rgb, PANEL_HEIGHT),
            _fit(_ir_of(frame, controller, max_depth_m), PANEL_HEIGHT),
            _map_with_path(small_map, site, track, run.poses[i]),
        ]
        gap = np.full((PANEL_HEIGHT, 6, 3), 20, np.uint8)
        yield np.concatenate([panel[0], gap, panel[1], gap, panel[2]], axis=1)


def write_video(
    path: Path, run, site, topdown, controller, max_depth_m: float, fps: int, progress: bool
) -> Path:
    """Write the survey animation atomically (GIF with Pillow, MP4 with OpenCV)."""
    frames = list(video_frames(run, site, topdown, controller, max_depth_m, progress))
    if not frames:
        raise UivnavError("the survey recorded no frames to animate")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    if path.suffix.lower() == ".gif":
        images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
                  for f in frames]  # fmt: skip
        images[0].save(tmp, save_all=True, append_images=images[1:],
                       duration=round(1000 / fps), loop=0, optimize=True)  # fmt: skip
    else:
        import cv2

        h, w = frames[0].shape[:2]
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise UivnavError(f"OpenCV cannot write MP4 here; use a .gif name instead of {path}")
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        writer.release()
    os.replace(tmp, path)
    return path
