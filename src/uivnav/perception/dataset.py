"""Perception datasets: render frames from procedural sites, and read them back validated.

The folder format is docs/design.md's (read and written by :mod:`uivnav.io`): ``frames.csv``
(one row per frame: id, world, seeds, pose, altitude, water parameters, image size), ``rgb/`` RGB
PNG, ``depth/`` 16-bit PNG in millimetres, ``seg/`` 8-bit PNG class ids, optional ``ir/``. Images
are written atomically before their row is appended, so a crash leaves at most a partial last
line, which the next append drops; rerunning
the same command continues where it stopped and produces the same frames (site ``i`` and
frame ``j`` draw from ``default_rng([seed, i, 101])`` and ``default_rng([seed, i, 202, j])``).
``dataset.json`` holds the settings a folder was started with: a rerun with more sites, tanks or
frames extends it, one with other settings or fewer is refused before anything is written.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from uivnav.errors import UivnavError, require_positive, require_seed
from uivnav.files import save_png, write_text
from uivnav.io.frames import (
    FRAMES_CSV,
    IMAGE_COLUMNS,
    WATER_FIELDS,
    append_frames,
    read_frames,
)
from uivnav.io.images import read_depth, read_rgb, read_seg
from uivnav.io.layout import frame_path, make_folders, write_frame
from uivnav.io.sitemap import OBSTACLE
from uivnav.parallel.tasks import RayConfig
from uivnav.perception.ir import DEFAULT_CMAP, segdepth

MAX_SITE_M = 400.0  # a generated site's side; its grid has 0.1 m cells
MAX_COUNT = 100_000  # sites, tanks, frames a site: more is a typo, not a dataset


@dataclass(frozen=True)
class DatasetConfig:
    """``uivnav dataset``: ``sites`` procedural reefs and ``tanks`` walled test tanks (after
    the reefs) × ``frames`` frames per site, into ``out``."""

    out: str = "data/perception"  # dataset folder
    sites: int = 20  # procedural sites
    tanks: int = 0  # walled test tanks (12–30 m across, after the sites)
    frames: int = 50  # per site
    ooi: str = "oyster"  # OOI kind: oyster | rock
    seed: int = 0  # site and frame seed
    width: int = 160  # image width, px
    height: int = 120  # image height, px
    site_size_m: tuple[float, float] = (40.0, 30.0)  # site size W,H, m
    altitude_m: tuple[float, float] = (2.0, 8.0)  # survey altitude range, m
    max_pitch_deg: float = 15.0  # largest camera pitch, deg
    step_m: tuple[float, float] = (0.5, 1.5)  # step range of the random survey walk, m
    clearance_m: float = 1.0  # horizontal distance kept from obstacles
    # share of each site's frames posed facing an obstacle 0.4–2.5 m away (the range the safety
    # layer must read; the survey walk keeps clearance_m), drawn from their own generator
    near_share: float = 0.0
    # spread (σ) of a near frame's heading about the obstacle: 20° faces it; 45° also puts it
    # beside the vehicle, at the edge of the view, where a vehicle drifting along it sees it
    near_heading_sd_deg: float = 20.0
    progress: bool = True  # progress bar on stderr
    ray: RayConfig | None = None  # render each site as a Ray task there (docs/scale-out.md)
    # domain randomization (Tobin et al. 2017): materials, light, water and camera drawn per
    # site and frame, recorded in frames.csv as dr_* columns; off = the benchmark's rendering
    randomize: bool = False
    randomize_share: float = 0.6  # share of sites randomized (the rest rendered as by default)
    pillars: tuple[int, int] = (2, 9)  # extra pillars ahead of the survey per randomized site

    def __post_init__(self) -> None:
        from uivnav.sim.world import OOI_KINDS

        require_seed(self.seed)
        if not isinstance(self.randomize, bool):
            raise UivnavError(f"randomize must be true or false, got {self.randomize!r}")
        share = self.randomize_share
        if not (isinstance(share, int | float) and 0.0 <= share <= 1.0):
            raise UivnavError(f"randomize_share must be in [0, 1], got {share!r}")
        lo_p, hi_p = self.pillars
        if not (isinstance(lo_p, int) and isinstance(hi_p, int) and 0 <= lo_p <= hi_p <= 50):
            raise UivnavError(
                f"pillars must be (low, high) with 0 ≤ low ≤ high ≤ 50, got {lo_p, hi_p}"
            )

        if not (1 <= self.sites <= MAX_COUNT and 1 <= self.frames <= MAX_COUNT):
            raise UivnavError(
                f"sites and frames must be 1..{MAX_COUNT}, got {self.sites} and {self.frames}"
            )
        if not 0 <= self.tanks <= MAX_COUNT:
            raise UivnavError(f"tanks must be 0..{MAX_COUNT}, got {self.tanks}")
        if self.ooi not in OOI_KINDS:
            raise UivnavError(f"ooi must be one of {OOI_KINDS}, got {self.ooi!r}")
        lo, hi = self.altitude_m
        if not 0.3 <= lo <= hi < math.inf:
            raise UivnavError(f"altitude_m must be (low, high) with 0.3 ≤ low ≤ high, got {lo, hi}")
        if not 0 <= self.max_pitch_deg <= 60:
            raise UivnavError(f"max_pitch_deg must be in [0, 60], got {self.max_pitch_deg}")
        near = self.near_share
        if not (isinstance(near, int | float) and 0.0 <= near <= 1.0):
            raise UivnavError(f"near_share must be in [0, 1], got {near!r}")
        spread = self.near_heading_sd_deg
        if isinstance(spread, bool) or not (isinstance(spread, int | float) and 0 <= spread <= 90):
            raise UivnavError(f"near_heading_sd_deg must be in [0, 90], got {spread!r}")
        if not 0 <= self.clearance_m < math.inf:
            raise UivnavError(f"clearance_m must be ≥ 0, got {self.clearance_m}")
        if not 0 < self.step_m[0] <= self.step_m[1] < math.inf:
            raise UivnavError(f"step_m must be (low, high) with 0 < low ≤ high, got {self.step_m}")
        if not (8 <= self.width <= 4096 and 8 <= self.height <= 4096):
            raise UivnavError(f"image size must be 8..4096 px, got {self.width}×{self.height}")
        w, h = self.site_size_m
        if not (8 <= w <= MAX_SITE_M and 8 <= h <= MAX_SITE_M):
            raise UivnavError(
                f"site_size_m must be 8..{MAX_SITE_M:g} m each way, got {w:g} × {h:g}"
            )


# --- reading ---------------------------------------------------------------------------------


class FrameDataset:
    """Frames of a dataset folder; items are ``(rgb float32 (3,H,W) in [0,1], target (1,H,W))``.

    ``task="depth"``: target is depth in metres; ``task="seg"``: the OOI mask (1 where seg == 1).
    ``ooi`` keeps only frames whose site has that OOI kind. Every read checks the file: a
    missing, corrupt or wrong-sized image, or a depth PNG that is not 16-bit, is a UivnavError
    naming the file.
    """

    def __init__(
        self, root: str | Path, task: str = "depth", ooi: str | None = None, frames=None
    ) -> None:
        if task not in ("depth", "seg"):
            raise UivnavError(f"task must be 'depth' or 'seg', got {task!r}")
        self.root = Path(root)
        self.task = task
        df = read_frames(self.root, True, IMAGE_COLUMNS) if frames is None else frames
        if ooi is not None:
            if "ooi" not in df.columns:
                raise UivnavError(f"{self.root / FRAMES_CSV} has no 'ooi' column to filter by")
            df = df[df["ooi"] == ooi]
        if len(df) == 0:
            what = f" with ooi {ooi!r}" if ooi else ""
            raise UivnavError(f"dataset {self.root} has no frames{what}")
        self.frames = df.reset_index(drop=True)

    def __len__(self) -> int:
        return len(self.frames)

    def subset(self, indices: Iterable[int]) -> FrameDataset:
        return FrameDataset(self.root, self.task, frames=self.frames.iloc[list(indices)])

    def sites(self) -> list[str]:
        return [str(s) for s in self.frames["world"]]

    def oois(self) -> list[str]:
        return sorted(set(self.frames["ooi"])) if "ooi" in self.frames.columns else []

    @property
    def max_depth_m(self) -> float:
        if "max_range_m" in self.frames.columns:  # own footage leaves it empty
            top = float(self.frames["max_range_m"].max())
            if math.isfinite(top):
                return top
        return 20.0

    def read(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame ``i`` as ``(rgb uint8 HxWx3, depth float32 HxW metres, seg uint8 HxW)``."""
        fid, size = self._frame(i)
        rgb = read_rgb(frame_path(self.root, "rgb", fid), size)
        depth = read_depth(frame_path(self.root, "depth", fid), size)
        seg = read_seg(frame_path(self.root, "seg", fid), size)
        return rgb, depth, seg

    def has(self, kind: str) -> bool:
        """Whether the folder has the image folder ``kind`` (own footage has no ``depth/``, and
        ``seg/`` only where masks were drawn)."""
        return (self.root / kind).is_dir()

    def read_rgb(self, i: int) -> np.ndarray:
        """Frame ``i``'s RGB, uint8 HxWx3."""
        fid, size = self._frame(i)
        return read_rgb(frame_path(self.root, "rgb", fid), size)

    def read_seg(self, i: int) -> np.ndarray:
        """Frame ``i``'s class ids, uint8 HxW."""
        fid, size = self._frame(i)
        return read_seg(frame_path(self.root, "seg", fid), size)

    def _frame(self, i: int) -> tuple[int, tuple[int, int]]:
        row = self.frames.iloc[i]
        return int(row["frame_id"]), (int(row["width"]), int(row["height"]))

    def _target(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        fid, size = self._frame(i)
        rgb = read_rgb(frame_path(self.root, "rgb", fid), size)
        if self.task == "depth":
            return rgb, read_depth(frame_path(self.root, "depth", fid), size)
        return rgb, (read_seg(frame_path(self.root, "seg", fid), size) == 1).astype(np.uint8)

    def __getitem__(self, i: int):
        """Item ``i`` as torch tensors (torch: the ``train`` extra)."""
        import torch

        rgb, target = self._target(i)
        x = torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)
        return x, torch.from_numpy(target.astype(np.float32))[None]

    def load(self, progress: bool = False, desc: str = "loading frames"):
        """All frames in memory as :class:`uivnav.perception.tensors.Tensors` (one image size;
        torch: the ``train`` extra)."""
        import torch

        from uivnav.perception.tensors import Tensors

        sizes = set(zip(self.frames["width"], self.frames["height"], strict=True))
        if len(sizes) != 1:
            raise UivnavError(f"dataset {self.root} mixes image sizes {sorted(sizes)}")
        rgbs, targets, depths, obstacles = [], [], [], []
        ranged = self.task == "depth" or self.has("depth")  # masks of own footage: no depth
        for i in tqdm(range(len(self)), desc=desc, disable=not progress, leave=False):
            if not ranged:
                rgbs.append(self.read_rgb(i))
                targets.append((self.read_seg(i) == 1).astype(np.uint8))
                continue
            rgb, depth, seg = self.read(i)
            rgbs.append(rgb)
            if self.task == "depth":
                targets.append(depth)
                obstacles.append(seg == OBSTACLE)
            else:
                targets.append((seg == 1).astype(np.uint8))
                depths.append(depth.astype(np.float16))
        rgb_t = torch.from_numpy(np.stack(rgbs)).permute(0, 3, 1, 2).contiguous()
        target_t = torch.from_numpy(np.stack(targets)[:, None])
        depth_m = torch.from_numpy(np.stack(depths)[:, None]) if depths else None
        obstacle = torch.from_numpy(np.stack(obstacles)[:, None]) if obstacles else None
        return Tensors(rgb_t, target_t, self.sites(), depth_m, obstacle)


def survey_trajectory(site, cfg: DatasetConfig, rng: np.random.Generator, n: int) -> list:
    """``n`` poses of a plausible survey: a random walk with smooth heading changes, varied
    altitude within ``cfg.altitude_m``, pitch within ±``cfg.max_pitch_deg``, at least
    ``cfg.clearance_m`` from obstacles (where the site allows) and inside the site; turns back
    near edges and obstacles."""
    from scipy import ndimage

    from uivnav.sim.vehicle import Pose

    lo, hi = cfg.altitude_m
    max_pitch = math.radians(cfg.max_pitch_deg)
    # distance between cell centres, less one cell: a lower bound of the distance to obstacle edges
    res = site.resolution_m
    clear = (ndimage.distance_transform_edt(site.classes != OBSTACLE) - 1.0) * res
    need = cfg.clearance_m if (clear >= cfg.clearance_m).any() else 0.0
    free = np.argwhere(clear >= need)
    row, col = free[int(rng.integers(len(free)))]
    xs, ys = site.cell_centres()
    x, y = float(xs[col]), float(ys[row])
    heading = float(rng.uniform(0, 2 * math.pi))
    alt = float(rng.uniform(lo, hi))
    pitch = float(rng.uniform(-max_pitch, max_pitch))
    margin = 0.5
    poses = []
    for _ in range(n):
        for _attempt in range(20):
            step = float(rng.uniform(*cfg.step_m))
            nx, ny = x + step * math.cos(heading), y + step * math.sin(heading)
            inside = margin <= nx < site.width_m - margin and margin <= ny < site.height_m - margin
            if inside and clear[site.cell(nx, ny)] >= need:
                x, y = nx, ny
                break
            heading = (heading + math.pi + rng.normal(0, 0.6)) % (2 * math.pi)
        heading = (heading + rng.normal(0, math.radians(20))) % (2 * math.pi)
        alt = float(np.clip(alt + rng.normal(0, 0.6), lo, hi))
        pitch = float(np.clip(0.6 * pitch + rng.normal(0, 0.5 * max_pitch), -max_pitch, max_pitch))
        floor = float(site.surface_height(x, y))
        z = min(float(site.relief[site.cell(x, y)]) + alt, site.water_depth_m - 0.3)
        z = max(z, floor + 0.3)
        poses.append(Pose(x, y, z, heading, pitch))
    return poses


STAMP = "dataset.json"  # the settings a dataset folder's frames were rendered with
EXTENT = ("out", "sites", "tanks", "frames", "progress", "ray")  # a rerun may change these


def _settings(cfg: DatasetConfig) -> dict:
    """What a folder's frames depend on besides how many there are, as JSON reads it back.
    A randomized site's pillars are placed along all its frames, so there ``frames`` too."""
    keep = [
        f.name
        for f in fields(cfg)
        if f.name not in EXTENT or (cfg.randomize and f.name == "frames")
    ]
    return json.loads(json.dumps({name: getattr(cfg, name) for name in keep}))


def _check_stamp(root: Path, cfg: DatasetConfig) -> None:
    """A UivnavError naming the first setting in which ``root``'s stamp differs from ``cfg``
    (settings the stamp lacks are not checked)."""
    path = root / STAMP
    if not path.is_file():
        return
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UivnavError(f"cannot read {path} ({exc}); use a new --out") from None
    stamped = doc.get("settings") if isinstance(doc, dict) else None
    if not isinstance(stamped, dict):
        raise UivnavError(f"{path} is not a dataset stamp; use a new --out")
    mine = _settings(cfg)
    for key, value in stamped.items():
        if key in mine and mine[key] != value:
            raise UivnavError(
                f"{root} holds frames of another run: {key} {value!r} there, {mine[key]!r} "
                f"here; use a new --out for these settings (or the folder's {key})"
            )


def _frames_done(root: Path, cfg: DatasetConfig) -> tuple[dict[int, int], int]:
    """Frames already written per site index, and the next free frame id (for resuming).

    The folder must hold frames of the same settings (its stamp; each row's site, OOI kind and
    image size) and no more sites or frames a site than ``cfg`` asks for; rows that other tools
    appended carry site_index −1 and are not checked. Reads only."""
    _check_stamp(root, cfg)
    if not (root / FRAMES_CSV).exists():
        return {}, 0
    df = read_frames(root, integer_ids=True)
    if len(df) == 0:
        return {}, 0
    missing = [c for c in ("site_index", "ooi", *IMAGE_COLUMNS) if c not in df.columns]
    if missing:
        raise UivnavError(
            f"{root / FRAMES_CSV} was not written by `uivnav dataset` (no {', '.join(missing)}); "
            "use a new --out"
        )
    ours = df[df["site_index"] >= 0]
    counts = {int(k): int(v) for k, v in ours.groupby("site_index").size().items()}
    beyond = bool(counts) and max(counts) >= cfg.sites + cfg.tanks
    most = max(counts.values(), default=0)
    if beyond or most > cfg.frames:
        what = "sites" if beyond else f"frames a site ({most})"
        raise UivnavError(
            f"{root} already holds more {what} than this run asks for (--sites {cfg.sites}, "
            f"--tanks {cfg.tanks}, --frames {cfg.frames}): nothing written; a smaller dataset "
            "needs a new --out"
        )
    for row in ours.itertuples():
        expected = (_site_name(cfg, int(row.site_index)), cfg.ooi, cfg.width, cfg.height)
        got = (row.world, row.ooi, int(row.width), int(row.height))
        if got != expected:
            raise UivnavError(
                f"{root} holds frames of another run (frame {row.frame_id}: site {got[0]}, ooi "
                f"{got[1]}, {got[2]}×{got[3]} px; this run: {expected[0]}, {cfg.ooi}, "
                f"{cfg.width}×{cfg.height} px); use another --out or the same options"
            )
    return counts, int(df["frame_id"].max()) + 1


def _site_name(cfg: DatasetConfig, index: int) -> str:
    return f"{'gen' if index < cfg.sites else 'tank'}_s{cfg.seed}_{index:04d}"


def _site(cfg: DatasetConfig, index: int, site_seed: int):
    """Site ``index`` of the dataset: a generated reef, or past ``cfg.sites`` a walled tank."""
    from uivnav.sim.scenarios import generate_site, generate_tank

    rng, name = np.random.default_rng(site_seed), _site_name(cfg, index)
    if index < cfg.sites:
        return generate_site(rng, ooi=cfg.ooi, size_m=cfg.site_size_m, name=name)
    return generate_tank(rng, ooi=cfg.ooi, name=name)


NEAR_RANGE_M = (0.4, 2.5)  # distance of a near-obstacle pose from the obstacle's edge


def _near_obstacle_poses(
    site, cfg: DatasetConfig, poses: list, index: int
) -> tuple[list, set[int]]:
    """``poses`` with a ``cfg.near_share`` of them (each frame drawn by its own generator, so
    the others stay as they were) moved to face an obstacle edge from ``NEAR_RANGE_M`` away,
    heading at it (σ ``cfg.near_heading_sd_deg``), at an altitude where the obstacle is in the
    vehicle's path; and the indices moved. A site without obstacles keeps its poses."""
    from dataclasses import replace

    from scipy import ndimage

    obstacle = site.classes == OBSTACLE
    edges = np.argwhere(obstacle & ~ndimage.binary_erosion(obstacle))
    if len(edges) == 0:
        return poses, set()
    xs, ys = site.cell_centres()
    free = ndimage.distance_transform_edt(~obstacle) * site.resolution_m
    lo, hi = cfg.altitude_m
    out, moved = list(poses), set()
    for j in range(len(poses)):
        rng = np.random.default_rng([cfg.seed, index, 505, j])
        if rng.random() >= cfg.near_share:
            continue
        for _attempt in range(20):
            row, col = edges[int(rng.integers(len(edges)))]
            bearing = float(rng.uniform(0, 2 * math.pi))  # from the edge out into the water
            dist = float(rng.uniform(*NEAR_RANGE_M))
            x = float(xs[col]) + dist * math.cos(bearing)
            y = float(ys[row]) + dist * math.sin(bearing)
            if not (0.5 <= x < site.width_m - 0.5 and 0.5 <= y < site.height_m - 0.5):
                continue
            if free[site.cell(x, y)] < 0.5 * NEAR_RANGE_M[0]:
                continue
            top = float(site.relief[row, col]) + site.obstacle_height_m  # in the path below it
            floor = float(site.surface_height(x, y))
            alt = float(rng.uniform(lo, hi))
            z = min(floor + alt, top - 0.2, site.water_depth_m - 0.3)
            z = max(z, floor + 0.3)
            off = rng.normal(0, math.radians(cfg.near_heading_sd_deg))
            heading = (bearing + math.pi + off) % (2 * math.pi)
            pitch = math.radians(float(rng.uniform(-cfg.max_pitch_deg, cfg.max_pitch_deg)))
            out[j] = replace(poses[j], x=x, y=y, z=z, heading=heading, pitch=pitch)
            moved.add(j)
            break
    return out, moved


def _add_pillars(site, poses: list, rng: np.random.Generator, count: int, clearance: float):
    """``site`` with up to ``count`` extra pillars (discs or square posts 0.2–1 m across,
    at 1.5–7 m in front of survey poses), each at least ``clearance`` from every pose and 1.5
    m from the start: near vertical obstacles of the frames' own colours, for the depth net."""
    from dataclasses import replace

    classes = site.classes.copy()
    xs, ys = site.cell_centres()
    px = np.array([p.x for p in poses])
    py = np.array([p.y for p in poses])
    for _ in range(count):
        pose = poses[int(rng.integers(len(poses)))]
        dist, ang = rng.uniform(1.5, 7.0), pose.heading + rng.normal(0.0, 0.35)
        cx, cy = pose.x + dist * math.cos(ang), pose.y + dist * math.sin(ang)
        rad, square = rng.uniform(0.1, 0.5), rng.random() < 0.4
        reach = rad * (math.sqrt(2.0) if square else 1.0)
        near_pose = float(np.min(np.hypot(px - cx, py - cy))) - reach < clearance
        near_start = math.hypot(site.start.x_m - cx, site.start.y_m - cy) < reach + 1.5
        if near_pose or near_start:
            continue
        dx, dy = np.abs(xs[None, :] - cx), np.abs(ys[:, None] - cy)
        mask = np.maximum(dx, dy) <= rad if square else np.hypot(dx, dy) <= rad
        classes[mask] = OBSTACLE
    height = float(rng.uniform(1.0, 10.0))  # blocks to tall pillars
    return replace(site, classes=classes, obstacle_height_m=height)


def _row(frame_id, site, index, site_seed, frame_seed, pose, alt, water, camera) -> dict:
    row = {
        "frame_id": frame_id,
        "world": site.name,
        "site_index": index,
        "ooi": site.ooi,
        "site_seed": site_seed,
        "seed": frame_seed,
        "x_m": pose.x,
        "y_m": pose.y,
        "z_m": pose.z,
        "heading_deg": math.degrees(pose.heading),
        "pitch_deg": math.degrees(pose.pitch),
        "altitude_m": alt,
        "water": water.name,
        "width": camera.width,
        "height": camera.height,
        "max_range_m": camera.max_range_m,
    }
    for f in WATER_FIELDS:
        for c, v in zip("rgb", getattr(water, f), strict=True):
            row[f"water_{f}_{c}"] = float(v)
    return row


def _render_site(job: tuple[DatasetConfig, int, int]) -> list[tuple]:
    """One task of :func:`make_dataset`: frames ``have``.. of site ``i`` as ``(rgb, depth, seg,
    row)``, each row's frame id left for the writer (ids follow the order of the sites)."""
    from uivnav.sim.camera import CameraConfig
    from uivnav.sim.optics import random_water
    from uivnav.sim.render import Renderer
    from uivnav.sim.vehicle import altitude

    cfg, i, have = job
    camera = CameraConfig(width=cfg.width, height=cfg.height)
    site_rng = np.random.default_rng([cfg.seed, i, 101])
    site_seed = int(site_rng.integers(1 << 31))
    site = _site(cfg, i, site_seed)
    water = random_water(site_rng)
    poses = survey_trajectory(site, cfg, site_rng, cfg.frames)
    near: set[int] = set()
    if cfg.near_share > 0:
        poses, near = _near_obstacle_poses(site, cfg, poses, i)
    dr_rng = np.random.default_rng([cfg.seed, i, 303])  # its own stream: default draws unchanged
    dr_on = cfg.randomize and dr_rng.random() < cfg.randomize_share
    site_dr: dict[str, float] = {}
    if dr_on:
        from uivnav.sim.optics import randomized_water
        from uivnav.sim.render_scene import draw_scene_randomization

        count = int(dr_rng.integers(cfg.pillars[0], cfg.pillars[1] + 1))
        site = _add_pillars(site, poses, dr_rng, count, cfg.clearance_m)
        water = randomized_water(dr_rng)
        site_dr = {"pillars": float(count), **draw_scene_randomization(dr_rng)}
    renderer = Renderer(site, camera=camera, water=water, seed=site_seed)
    if dr_on:
        renderer.randomize(site_dr)
    frames = []
    for j in range(have, cfg.frames):
        frame_seed = int(np.random.default_rng([cfg.seed, i, 202, j]).integers(1 << 31))
        alt = altitude(site, poses[j])
        row = _row(None, site, i, site_seed, frame_seed, poses[j], alt, water, camera)
        if cfg.near_share > 0:
            row["near_obstacle"] = int(j in near)
        if cfg.randomize:  # every row of a randomized dataset has every dr_* column
            row.update(dict.fromkeys(dr_columns()))
        if dr_on:
            frame, frame_dr = _randomized_frame(renderer, poses[j], cfg, i, j)
            row.update({f"dr_{k}": v for k, v in {"on": 1.0, **site_dr, **frame_dr}.items()})
        else:
            frame = renderer.render(poses[j], np.random.default_rng(frame_seed))
            if cfg.randomize:
                row["dr_on"] = 0.0
        frames.append((frame.rgb, frame.depth, frame.seg, row))
    return frames


def dr_columns() -> list[str]:
    """The ``dr_*`` frames.csv columns of a randomized dataset (a site not randomized has
    ``dr_on`` 0 and the others empty)."""
    from uivnav.sim.camera import draw_camera_response
    from uivnav.sim.render import draw_vehicle_light
    from uivnav.sim.render_scene import draw_scene_randomization

    rng = np.random.default_rng(0)
    keys = ["on", "pillars", *draw_scene_randomization(rng), *draw_vehicle_light(rng)]
    return [f"dr_{k}" for k in keys + list(draw_camera_response(rng))]


def _randomized_frame(renderer, pose, cfg: DatasetConfig, i: int, j: int):
    """Frame ``j`` of randomized site ``i``: rendered noise-free, then a lamp at the camera
    and a randomized camera response (drawn from ``default_rng([seed, i, 404, j])``)."""
    from uivnav.sim.camera import apply_camera_response, draw_camera_response
    from uivnav.sim.render import Frame, add_vehicle_light, draw_vehicle_light

    rng = np.random.default_rng([cfg.seed, i, 404, j])
    params = {**draw_vehicle_light(rng), **draw_camera_response(rng)}
    frame = renderer.render(pose, None)
    rgb = add_vehicle_light(frame.rgb, frame.depth, renderer.camera, renderer.water, params)
    return Frame(apply_camera_response(rgb, params), frame.depth, frame.seg), params


def make_dataset(cfg: DatasetConfig) -> Path:
    """Render ``(cfg.sites + cfg.tanks) × cfg.frames`` frames into ``cfg.out``; resumes an
    interrupted run, and extends a finished one with more sites, tanks or frames a site. Each
    unfinished site is one task (in this process, or a Ray task with ``cfg.ray``); sites are
    written in order, so the files do not depend on where they were rendered. A site that fails
    twice is named in the error, after the others are written."""
    from uivnav.parallel.tasks import connect, failure_report, run_tasks

    if cfg.ray is not None:
        connect(cfg.ray)  # a bad address or a missing Ray fails before anything is written
    done, next_id = _frames_done(Path(cfg.out), cfg)
    root = make_folders(cfg.out)
    if not done and not (root / STAMP).is_file():  # a folder of older runs stays unstamped
        write_text(root / STAMP, json.dumps({"settings": _settings(cfg)}, indent=2) + "\n")
    todo = [i for i in range(cfg.sites + cfg.tanks) if done.get(i, 0) < cfg.frames]
    jobs = [(cfg, i, done.get(i, 0)) for i in todo]
    failed = []
    for outcome in run_tasks(
        _render_site, jobs, [_site_name(cfg, i) for i in todo], ray=cfg.ray, ordered=True,
        desc="rendering sites", unit="site", progress=cfg.progress,
    ):  # fmt: skip
        if not outcome.ok:
            failed.append(outcome)
            continue
        rows = []
        for rgb, depth, seg, row in outcome.value:
            write_frame(root, next_id, rgb, depth, seg)
            rows.append({**row, "frame_id": next_id})
            next_id += 1
            if len(rows) >= 16:
                append_frames(root, rows)
                rows = []
        if rows:
            append_frames(root, rows)
    if failed:
        raise UivnavError(
            f"{failure_report(failed, len(jobs))}; the other sites are written: rerun the same "
            "command to render the rest"
        )
    return root


def write_ir(
    root: str | Path,
    perception=None,
    subdir: str = "ir",
    max_depth_m: float | None = None,
    cmap: str | None = None,
    progress: bool = True,
) -> Path:
    """Write ``root/subdir/`` with the SegDepth IR of every frame, and last its stamp.

    ``perception`` (a :class:`uivnav.perception.infer.Perception`) builds it from the RGB frames;
    None uses the ground-truth depth and seg. ``max_depth_m``/``cmap`` default to the
    perception source's (ground truth: the dataset's max range and the default colormap). The
    folder is built beside and replaces the old one whole (every frame rendered again), so a
    failed run leaves the old folder, and a stale one (the dataset grew) is rebuilt.
    """
    from uivnav.files import atomic_folder
    from uivnav.io.layout import frame_file_name, write_ir_stamp

    if max_depth_m is not None:
        require_positive(max_depth_m, "max_depth_m", "metres")
    ds = FrameDataset(root)
    if perception is not None:
        max_depth_m = max_depth_m or perception.max_depth_m
        cmap = cmap or perception.cmap
    max_depth_m = max_depth_m or ds.max_depth_m
    cmap = cmap or DEFAULT_CMAP
    if not subdir or "/" in subdir or subdir in ("rgb", "depth", "seg", ".", ".."):
        raise UivnavError(f"IR folder must be a new plain folder name, got {subdir!r}")
    if perception is None and not ds.has("depth"):
        raise UivnavError(
            f"{ds.root} has no ground-truth depth/ (own footage?): give --depth-model and "
            "--seg-model to build the IR from the nets"
        )
    ids = list(ds.frames["frame_id"])
    out = ds.root / subdir
    with atomic_folder(out, replace=True) as tmp:
        for i in tqdm(range(len(ds)), desc=f"writing {subdir}/", disable=not progress):
            if perception is not None and not perception.needs_truth:
                depth, seg = perception.predict(ds.read_rgb(i))
            else:
                rgb, depth, seg = ds.read(i)
                if perception is not None:
                    depth, seg = perception.predict(rgb, (depth, seg))
            ir = segdepth(depth, seg, max_depth_m, cmap)
            save_png(ir, tmp / frame_file_name(ids[i]))
        write_ir_stamp(tmp, ids, _ir_made_by(perception, max_depth_m, cmap))
    return out


def _ir_made_by(perception, max_depth_m: float, cmap: str) -> dict:
    """What made an IR folder, for its stamp: the source, its nets (file, SHA-256 and how
    their outputs are read), the depth scale and the colormap."""
    import hashlib
    from dataclasses import asdict

    made = {"source": "ground-truth", "max_depth_m": float(max_depth_m), "cmap": cmap}
    if perception is None or perception.needs_truth:
        return made
    nets = {}
    for role, model in (("depth", perception.depth_model), ("seg", perception.seg_model)):
        path = Path(model.name)
        digest = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
        nets[role] = {"file": model.name, "sha256": digest}
    spec = {"depth": asdict(perception.depth_spec), "seg": asdict(perception.seg_spec)}
    return {**made, "source": perception.source, "nets": nets, "specs": spec}
