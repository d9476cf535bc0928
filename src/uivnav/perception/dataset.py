"""Perception datasets: render frames from procedural sites, and read them back validated.

The folder format is DESIGN.md's: ``frames.csv`` (one row per frame: id, world, seeds, pose,
altitude, water parameters, image size), ``rgb/`` RGB PNG, ``depth/`` 16-bit PNG in millimetres,
``seg/`` 8-bit PNG class ids, optional ``ir/``. Images are written atomically before their row
is appended, so a crash leaves at most a partial last line, which the next run drops; rerunning
the same command continues where it stopped and produces the same frames (site ``i`` and
frame ``j`` draw from ``default_rng([seed, i, 101])`` and ``default_rng([seed, i, 202, j])``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError
from torch.utils.data import Dataset
from tqdm import tqdm

from uivnav.errors import UivnavError
from uivnav.files import save_png
from uivnav.perception.ir import DEFAULT_CMAP, segdepth

FRAMES_CSV = "frames.csv"
POSE_COLUMNS = ["x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "altitude_m"]
WATER_FIELDS = ("beta_d", "beta_b", "b_inf", "k_d")
WATER_COLUMNS = ["water"] + [f"water_{f}_{c}" for f in WATER_FIELDS for c in "rgb"]
COLUMNS = [
    "frame_id",
    "world",
    "site_index",
    "ooi",
    "site_seed",
    "seed",
    *POSE_COLUMNS,
    *WATER_COLUMNS,
    "width",
    "height",
    "max_range_m",
]
MM = 1000.0
SEG_MAX_ID = 2


@dataclass(frozen=True)
class DatasetConfig:
    """``uivnav dataset``: ``sites`` procedural reefs and ``tanks`` walled test tanks (after
    the reefs) × ``frames`` frames per site, into ``out``."""

    out: str = "data/perception"
    sites: int = 20
    tanks: int = 0
    frames: int = 50  # per site
    ooi: str = "oyster"
    seed: int = 0
    width: int = 160
    height: int = 120
    site_size_m: tuple[float, float] = (40.0, 30.0)
    altitude_m: tuple[float, float] = (2.0, 8.0)
    max_pitch_deg: float = 15.0
    step_m: tuple[float, float] = (0.5, 1.5)
    clearance_m: float = 1.0  # horizontal distance kept from obstacles
    progress: bool = True

    def __post_init__(self) -> None:
        from uivnav.sim.world import OOI_KINDS

        if self.sites < 1 or self.frames < 1:
            raise UivnavError(f"sites and frames must be ≥ 1, got {self.sites} and {self.frames}")
        if self.tanks < 0:
            raise UivnavError(f"tanks must be ≥ 0, got {self.tanks}")
        if self.ooi not in OOI_KINDS:
            raise UivnavError(f"ooi must be one of {OOI_KINDS}, got {self.ooi!r}")
        lo, hi = self.altitude_m
        if not 0.3 <= lo <= hi:
            raise UivnavError(f"altitude_m must be (low, high) with 0.3 ≤ low ≤ high, got {lo, hi}")
        if not 0 <= self.max_pitch_deg <= 60:
            raise UivnavError(f"max_pitch_deg must be in [0, 60], got {self.max_pitch_deg}")
        if self.clearance_m < 0:
            raise UivnavError(f"clearance_m must be ≥ 0, got {self.clearance_m}")
        if not 0 < self.step_m[0] <= self.step_m[1]:
            raise UivnavError(f"step_m must be (low, high) with 0 < low ≤ high, got {self.step_m}")


# --- reading ---------------------------------------------------------------------------------


def _read_image(path: Path, what: str) -> Image.Image:
    if not path.is_file():
        raise UivnavError(f"{what} image {path} does not exist")
    try:
        img = Image.open(path)
        img.load()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise UivnavError(f"{what} image {path} is corrupt or not a PNG ({exc})") from None
    return img


def _check_size(img: Image.Image, path: Path, what: str, size: tuple[int, int]) -> None:
    if img.size != size:
        raise UivnavError(
            f"{what} image {path} is {img.size[0]}×{img.size[1]} px, expected {size[0]}×{size[1]}"
        )


def read_rgb(path: Path, size: tuple[int, int]) -> np.ndarray:
    """An RGB PNG as ``uint8 (H, W, 3)``; ``size`` is (W, H)."""
    img = _read_image(path, "RGB")
    _check_size(img, path, "RGB", size)
    if img.mode != "RGB":
        raise UivnavError(f"RGB image {path} has mode {img.mode!r}, expected 8-bit 'RGB'")
    return np.array(img)


def read_depth(path: Path, size: tuple[int, int]) -> np.ndarray:
    """A 16-bit millimetre depth PNG as ``float32 (H, W)`` metres."""
    img = _read_image(path, "depth")
    _check_size(img, path, "depth", size)
    arr = np.asarray(img)
    if img.mode not in ("I;16", "I;16B", "I;16L", "I") or arr.dtype.itemsize < 2:
        raise UivnavError(
            f"depth image {path} is mode {img.mode!r}; expected a 16-bit greyscale PNG (mm)"
        )
    return arr.astype(np.float32) / MM


def read_seg(path: Path, size: tuple[int, int]) -> np.ndarray:
    """An 8-bit class-id PNG as ``uint8 (H, W)`` (ids 0 sand, 1 OOI, 2 obstacle)."""
    img = _read_image(path, "seg")
    _check_size(img, path, "seg", size)
    if img.mode != "L":
        raise UivnavError(f"seg image {path} has mode {img.mode!r}, expected 8-bit greyscale 'L'")
    arr = np.asarray(img)
    if arr.max(initial=0) > SEG_MAX_ID:
        raise UivnavError(f"seg image {path} holds class id {arr.max()} > {SEG_MAX_ID}")
    return arr


def _repair_csv(path: Path) -> None:
    """Drop a partial last line left by a crash mid-append."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)


def read_frames_csv(root: str | Path):
    """``frames.csv`` of a dataset folder as a pandas DataFrame (validated columns)."""
    import pandas as pd

    path = Path(root) / FRAMES_CSV
    if not path.is_file():
        raise UivnavError(f"{root} is not a dataset folder (no {FRAMES_CSV})")
    _repair_csv(path)
    try:
        df = pd.read_csv(path, dtype={"world": str, "ooi": str, "water": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise UivnavError(f"{path} is not a valid frames table ({exc})") from None
    missing = [c for c in ("frame_id", "world", "width", "height") if c not in df.columns]
    if missing:
        raise UivnavError(f"{path} lacks the columns {missing}")
    return df


def frame_name(frame_id: int) -> str:
    return f"{int(frame_id):06d}.png"


class FrameDataset(Dataset):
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
        df = read_frames_csv(self.root) if frames is None else frames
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
        if "max_range_m" in self.frames.columns:
            return float(self.frames["max_range_m"].max())
        return 20.0

    def read(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame ``i`` as ``(rgb uint8 HxWx3, depth float32 HxW metres, seg uint8 HxW)``."""
        row = self.frames.iloc[i]
        size = (int(row["width"]), int(row["height"]))
        name = frame_name(row["frame_id"])
        rgb = read_rgb(self.root / "rgb" / name, size)
        depth = read_depth(self.root / "depth" / name, size)
        seg = read_seg(self.root / "seg" / name, size)
        return rgb, depth, seg

    def _target(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        row = self.frames.iloc[i]
        size = (int(row["width"]), int(row["height"]))
        name = frame_name(row["frame_id"])
        rgb = read_rgb(self.root / "rgb" / name, size)
        if self.task == "depth":
            return rgb, read_depth(self.root / "depth" / name, size)
        return rgb, (read_seg(self.root / "seg" / name, size) == 1).astype(np.uint8)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        rgb, target = self._target(i)
        x = torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)
        return x, torch.from_numpy(target.astype(np.float32))[None]

    def load(self, progress: bool = False, desc: str = "loading frames"):
        """All frames in memory as :class:`uivnav.perception.train.Tensors` (one image size)."""
        from uivnav.perception.train import Tensors

        sizes = set(zip(self.frames["width"], self.frames["height"], strict=True))
        if len(sizes) != 1:
            raise UivnavError(f"dataset {self.root} mixes image sizes {sorted(sizes)}")
        rgbs, targets, depths = [], [], []
        for i in tqdm(range(len(self)), desc=desc, disable=not progress, leave=False):
            rgb, depth, seg = self.read(i)
            rgbs.append(rgb)
            if self.task == "depth":
                targets.append(depth)
            else:
                targets.append((seg == 1).astype(np.uint8))
                depths.append(depth.astype(np.float16))
        rgb_t = torch.from_numpy(np.stack(rgbs)).permute(0, 3, 1, 2).contiguous()
        target_t = torch.from_numpy(np.stack(targets)[:, None])
        depth_m = torch.from_numpy(np.stack(depths)[:, None]) if depths else None
        return Tensors(rgb_t, target_t, self.sites(), depth_m)


# --- writing ---------------------------------------------------------------------------------


def write_frame(root: Path, frame_id: int, rgb, depth, seg) -> None:
    """Write one frame's three PNGs atomically (depth as 16-bit millimetres)."""
    name = frame_name(frame_id)
    mm = np.clip(np.round(np.asarray(depth, np.float64) * MM), 0, 65535).astype(np.uint16)
    save_png(np.ascontiguousarray(rgb, np.uint8), root / "rgb" / name)
    save_png(mm, root / "depth" / name)
    save_png(np.ascontiguousarray(seg, np.uint8), root / "seg" / name)


def _append_rows(path: Path, rows: Sequence[dict]) -> None:
    """Append rows to frames.csv in one write (with a header for a new file)."""
    new = not path.exists() or path.stat().st_size == 0
    lines = [",".join(COLUMNS)] if new else []
    for r in rows:
        lines.append(",".join(_csv_value(r[c]) for c in COLUMNS))
    with open(path, "a", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _csv_value(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    text = str(v)
    if any(ch in text for ch in ',"\n'):
        raise UivnavError(f"value {text!r} cannot be written to frames.csv")
    return text


def survey_trajectory(site, cfg: DatasetConfig, rng: np.random.Generator, n: int) -> list:
    """``n`` poses of a plausible survey: a random walk with smooth heading changes, varied
    altitude within ``cfg.altitude_m``, pitch within ±``cfg.max_pitch_deg``, at least
    ``cfg.clearance_m`` from obstacles (where the site allows) and inside the site; turns back
    near edges and obstacles."""
    from scipy import ndimage

    from uivnav.sim.vehicle import Pose
    from uivnav.sim.world import OBSTACLE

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


def _frames_done(root: Path, cfg: DatasetConfig) -> tuple[dict[int, int], int]:
    """Frames already written per site index, and the next free frame id (for resuming).

    Rows of earlier runs must come from the same seed, OOI kind and image size (rows that other
    tools appended carry site_index −1 and are not checked)."""
    if not (root / FRAMES_CSV).exists():
        return {}, 0
    df = read_frames_csv(root)
    if len(df) == 0:
        return {}, 0
    if "site_index" not in df.columns:
        raise UivnavError(
            f"{root / FRAMES_CSV} was not written by `uivnav dataset`; use a new --out"
        )
    ours = df[df["site_index"] >= 0]
    for row in ours.itertuples():
        expected = (_site_name(cfg, int(row.site_index)), cfg.ooi, cfg.width, cfg.height)
        got = (row.world, row.ooi, int(row.width), int(row.height))
        if got != expected:
            raise UivnavError(
                f"{root} holds frames of another run (frame {row.frame_id}: site {got[0]}, ooi "
                f"{got[1]}, {got[2]}×{got[3]} px; this run: {expected[0]}, {cfg.ooi}, "
                f"{cfg.width}×{cfg.height} px); use another --out or the same options"
            )
    counts = {int(k): int(v) for k, v in ours.groupby("site_index").size().items()}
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


def make_dataset(cfg: DatasetConfig) -> Path:
    """Render ``(cfg.sites + cfg.tanks) × cfg.frames`` frames into ``cfg.out``; resumes an
    interrupted run."""
    from uivnav.sim.camera import CameraConfig
    from uivnav.sim.optics import random_water
    from uivnav.sim.render import Renderer
    from uivnav.sim.vehicle import altitude

    root = Path(cfg.out)
    for sub in ("rgb", "depth", "seg"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    csv = root / FRAMES_CSV
    done, next_id = _frames_done(root, cfg)
    camera = CameraConfig(width=cfg.width, height=cfg.height)
    n_sites = cfg.sites + cfg.tanks
    bar = tqdm(total=n_sites * cfg.frames, desc="rendering frames", disable=not cfg.progress)
    bar.update(sum(min(done.get(i, 0), cfg.frames) for i in range(n_sites)))
    for i in range(n_sites):
        have = done.get(i, 0)
        if have >= cfg.frames:
            continue
        site_rng = np.random.default_rng([cfg.seed, i, 101])
        site_seed = int(site_rng.integers(1 << 31))
        site = _site(cfg, i, site_seed)
        water = random_water(site_rng)
        poses = survey_trajectory(site, cfg, site_rng, cfg.frames)
        renderer = Renderer(site, camera=camera, water=water, seed=site_seed)
        rows = []
        for j in range(have, cfg.frames):
            frame_seed = int(np.random.default_rng([cfg.seed, i, 202, j]).integers(1 << 31))
            frame = renderer.render(poses[j], np.random.default_rng(frame_seed))
            write_frame(root, next_id, frame.rgb, frame.depth, frame.seg)
            alt = altitude(site, poses[j])
            rows.append(_row(next_id, site, i, site_seed, frame_seed, poses[j], alt, water, camera))
            next_id += 1
            bar.update(1)
            if len(rows) >= 16:
                _append_rows(csv, rows)
                rows = []
        if rows:
            _append_rows(csv, rows)
    bar.close()
    return root


def write_ir(
    root: str | Path,
    perception=None,
    subdir: str = "ir",
    max_depth_m: float | None = None,
    cmap: str | None = None,
    progress: bool = True,
) -> Path:
    """Write ``root/subdir/`` with the SegDepth IR of every frame.

    ``perception`` (a :class:`uivnav.perception.infer.Perception`) builds it from the RGB frames;
    None uses the ground-truth depth and seg. ``max_depth_m``/``cmap`` default to the
    perception source's (ground truth: the dataset's max range and the default colormap).
    """
    ds = FrameDataset(root)
    if perception is not None:
        max_depth_m = max_depth_m or perception.max_depth_m
        cmap = cmap or perception.cmap
    max_depth_m = max_depth_m or ds.max_depth_m
    cmap = cmap or DEFAULT_CMAP
    if not subdir or "/" in subdir or subdir in ("rgb", "depth", "seg", ".", ".."):
        raise UivnavError(f"IR folder must be a new plain folder name, got {subdir!r}")
    out = ds.root / subdir
    out.mkdir(exist_ok=True)
    for i in tqdm(range(len(ds)), desc=f"writing {subdir}/", disable=not progress):
        rgb, depth, seg = ds.read(i)
        if perception is not None:
            depth, seg = perception.predict(rgb, (depth, seg))
        ir = segdepth(depth, seg, max_depth_m, cmap)
        save_png(ir, out / frame_name(ds.frames["frame_id"][i]))
    return out
