"""``uivnav survey``: fly one controller over one site; write its map, metrics and a video.

Outputs in ``out``: ``trajectory.png`` (the path over the top-down map, with axes, keys and the
run's metrics), ``metrics.json`` and, with ``video``, an animation (GIF, or MP4 through OpenCV)
showing side by side, each panel labelled, the camera frame, the IR the controller acted on
(recorded as it flew: the trained nets' seen IR for ``uivnav``, the ground-truth IR for every
method without a Navigator) and the top-down map with the trajectory so far.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from uivnav.errors import UivnavError, require_budget, require_seed
from uivnav.files import write_text
from uivnav.sim.camera import CameraConfig
from uivnav.sim.world import SiteMap, load_site

VIDEO_SUFFIXES = (".gif", ".mp4")
PANEL_HEIGHT = 240


@dataclass(frozen=True)
class SurveyConfig:
    """One survey: ``scenario`` or ``world`` (a site-map YAML), a controller name, outputs."""

    scenario: str | None = "e_shape"  # a benchmark scenario
    world: str | None = None  # a site-map YAML file (instead of a scenario)
    controller: str = "random"  # a benchmark method: uivnav, uivnav-gt-ir, expert, bcd, bb, random
    out: str = "runs/survey"  # output folder
    seed: int = 0  # scene, noise and controller seed
    budget_m: float | None = None  # distance budget, m (default: 2 × the site's diagonal)
    video: str | None = None  # also write an animation (.gif or .mp4)
    fps: int = 8  # animation frames per second
    models_dir: str | None = None  # models folder (default: the shipped ones)
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        if self.video is not None and Path(self.video).suffix.lower() not in VIDEO_SUFFIXES:
            raise UivnavError(f"video must end in one of {VIDEO_SUFFIXES}, got {self.video!r}")
        if self.budget_m is not None:
            require_budget(self.budget_m)
        require_seed(self.seed)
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
    controller = _IrRecorder(spec.build(ctx))
    budget = cfg.budget_m or (default_budget_m(site) if spec.uses_budget else None)
    run = fly(
        site, controller, camera=camera, vehicle=vehicle, budget_m=budget, seed=cfg.seed,
        record_frames=cfg.video is not None,
    )  # fmt: skip
    topdown = site_image(site)
    metrics = {**run.metrics, "termination": run.termination, "site": site.name,
               "controller": cfg.controller, "seed": cfg.seed, "budget_m": budget}  # fmt: skip
    _plot_run(site, run, metrics, out / "trajectory.png")
    write_text(out / "metrics.json", json.dumps(metrics, indent=2))
    if cfg.video:
        try:
            write_video(Path(cfg.video), run, site, topdown, controller.irs, camera.max_range_m,
                        cfg.fps, cfg.progress)  # fmt: skip
        except OSError as exc:
            raise UivnavError(f"cannot write the video {cfg.video!r} ({exc.strerror})") from None
    return metrics


class _IrRecorder:
    """Wraps a controller and keeps the IR its Navigator built each step (None without one), so
    the video shows what the policy saw, memory and all."""

    def __init__(self, inner) -> None:
        self.inner, self.irs = inner, []
        self.name, self.needs_frames = inner.name, inner.needs_frames

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self, prior, start, vehicle, rng) -> None:
        self.irs = []
        self.inner.reset(prior, start, vehicle, rng)

    def act(self, obs):
        action = self.inner.act(obs)
        navigator = getattr(self.inner, "navigator", None)
        ir = None if navigator is None else navigator.last_ir
        self.irs.append(None if ir is None else ir.copy())
        return action

    def done(self) -> bool:
        return self.inner.done()


def _plot_run(site: SiteMap, run, metrics: dict, path: Path) -> None:
    """trajectory.png: the benchmark's trajectory figure for this one run."""
    from uivnav.evaluate.plots import plot_trajectories

    row = {**metrics, "seed": run.seed}
    flown = {metrics["controller"]: {"path": run.path, "row": row}}
    budget = metrics["budget_m"] or metrics["path_length_m"]
    site_summary = {"ooi_area_share": site.area_share(1), "budget_m": budget}
    plot_trajectories(site, flown, site_summary, path)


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


def _ir_of(frame, ir, max_depth_m: float) -> np.ndarray:
    """The IR the controller saw (recorded), else the ground truth's (no Navigator, or a frame
    it held course on)."""
    from uivnav.perception.ir import segdepth

    return ir if ir is not None else segdepth(frame.depth, frame.seg, max_depth_m)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    """A panel with its caption in a dark band along the top."""
    out = Image.fromarray(img)
    draw = ImageDraw.Draw(out)
    draw.rectangle((0, 0, out.width, 15), fill=(20, 20, 20))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(out)


def _fit(img: np.ndarray, height: int) -> np.ndarray:
    w = round(img.shape[1] * height / img.shape[0])
    return np.asarray(Image.fromarray(img).resize((w, height), Image.Resampling.NEAREST))


def video_frames(
    run, site: SiteMap, topdown: np.ndarray, irs: list, max_depth_m: float, progress: bool = True
):
    """Panels (camera | IR | map so far), each labelled, one per control step."""
    from tqdm import tqdm

    small_map = _fit(topdown, PANEL_HEIGHT)
    for i, frame in enumerate(tqdm(run.frames, desc="video", disable=not progress)):
        track = run.poses[: i + 1, :3]
        ir = irs[i] if i < len(irs) else None
        flown = float(np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1).sum())
        panel = [
            _label(_fit(frame.rgb, PANEL_HEIGHT), f"{run.method}: camera, step {i}"),
            _label(
                _fit(_ir_of(frame, ir, max_depth_m), PANEL_HEIGHT),
                "IR: OOI in colour by depth, rest grey",
            ),  # fmt: skip
            _label(
                _map_with_path(small_map, site, track, run.poses[i]),
                f"map: {flown:.0f} m flown (yellow), start square",
            ),  # fmt: skip
        ]
        gap = np.full((PANEL_HEIGHT, 6, 3), 20, np.uint8)
        yield np.concatenate([panel[0], gap, panel[1], gap, panel[2]], axis=1)


def write_video(
    path: Path, run, site, topdown, irs: list, max_depth_m: float, fps: int, progress: bool
) -> Path:
    """Write the survey animation atomically (GIF with Pillow, MP4 with OpenCV)."""
    frames = list(video_frames(run, site, topdown, irs, max_depth_m, progress))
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
