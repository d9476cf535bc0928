"""Reading the frames of a dataset folder (DESIGN.md) for labelling.

A dataset folder holds ``frames.csv`` (one row per frame, column ``frame_id``) and per frame
``rgb/NAME``, ``depth/NAME`` (16-bit millimetres), ``seg/NAME`` (class ids) and optionally
``ir/NAME``, where NAME is ``{id:06d}.png`` for an integer id (as ``uivnav dataset`` writes them,
see ``uivnav.perception.dataset.frame_name``) and ``<id>.png`` otherwise. The IR shown to a
labeller is ``ir/NAME`` when the folder has an ``ir/`` folder, else Algorithm 1
(:func:`uivnav.perception.ir.segdepth`) on depth and seg, with depth scaled by the
``max_range_m`` column of frames.csv when it has one (as ``uivnav ir`` does).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from uivnav.errors import UivnavError
from uivnav.perception.ir import DEFAULT_CMAP, segdepth


@dataclass
class Dataset:
    """The labellable frames of a dataset folder, in frames.csv order."""

    root: Path
    frame_ids: list[str]
    columns: dict[str, dict[str, str]] = field(default_factory=dict)  # frame_id -> frames.csv row
    problems: list[str] = field(default_factory=list)
    ir_dir: bool = False
    max_depth_m: float | None = None  # the largest max_range_m of frames.csv, if it has one

    def __len__(self) -> int:
        return len(self.frame_ids)

    def path(self, kind: str, frame_id: str) -> Path:
        return self.root / kind / file_name(frame_id)


def file_name(frame_id: str) -> str:
    """The image file name of a frame id: ``{id:06d}.png`` for integers, else ``<id>.png``."""
    return f"{int(frame_id):06d}.png" if frame_id.isdigit() else f"{frame_id}.png"


def open_dataset(root: str | Path, need: tuple[str, ...] = ("ir",)) -> Dataset:
    """Open a dataset folder; frames whose images are missing are left out and reported.

    ``need`` names what each frame must have: ``ir`` (ir/ or depth/+seg/), ``depth``, ``seg``,
    ``rgb``. A folder without frames.csv or without any usable frame is a UivnavError.
    """
    root = Path(root)
    if not root.is_dir():
        raise UivnavError(f"dataset folder {str(root)!r} does not exist")
    csv_path = root / "frames.csv"
    if not csv_path.is_file():
        raise UivnavError(
            f"dataset folder {str(root)!r} has no frames.csv (make one with `uivnav dataset`)"
        )
    try:
        with csv_path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UivnavError(f"cannot read {str(csv_path)!r} ({exc})") from None
    if rows and "frame_id" not in rows[0]:
        raise UivnavError(f"{str(csv_path)!r} has no frame_id column")
    ir_dir = (root / "ir").is_dir()
    ds = Dataset(root, [], ir_dir=ir_dir)
    seen: set[str] = set()
    for row in rows:
        fid = (row.get("frame_id") or "").strip()
        if not fid or fid in seen:
            continue
        seen.add(fid)
        kinds = []
        for kind in need:
            if kind == "ir":
                kinds += ["ir"] if ir_dir else ["depth", "seg"]
            else:
                kinds.append(kind)
        missing = [k for k in dict.fromkeys(kinds) if not ds.path(k, fid).is_file()]
        if missing:
            names = ", ".join(f"{k}/{file_name(fid)}" for k in missing)
            ds.problems.append(f"frame {fid}: missing {names}")
            continue
        ds.frame_ids.append(fid)
        ds.columns[fid] = row
    ranges = [as_float(r.get("max_range_m")) for r in ds.columns.values()]
    ranges = [v for v in ranges if v is not None and v > 0]
    ds.max_depth_m = max(ranges) if ranges else None
    if not ds.frame_ids:
        detail = f" ({ds.problems[0]}{' …' if len(ds.problems) > 1 else ''})" if ds.problems else ""
        raise UivnavError(f"dataset folder {str(root)!r} has no usable frames{detail}")
    return ds


def as_float(text: str | None) -> float | None:
    try:
        return float(text) if text else None
    except ValueError:
        return None


def read_png(path: Path) -> np.ndarray:
    """Decode a PNG fully; an unreadable or truncated file is a UivnavError naming it."""
    try:
        with Image.open(path) as im:
            im.load()
            return np.asarray(im)
    except FileNotFoundError:
        raise UivnavError(f"image {str(path)!r} does not exist") from None
    except (OSError, ValueError, SyntaxError) as exc:
        reason = str(exc) if str(path) not in str(exc) else "not a readable image"
        raise UivnavError(f"image {str(path)!r} is corrupt ({reason})") from None


def load_depth(ds: Dataset, frame_id: str) -> np.ndarray:
    """Depth in metres (float32) from the 16-bit millimetre PNG."""
    arr = read_png(ds.path("depth", frame_id))
    if arr.ndim != 2:
        raise UivnavError(f"depth image of frame {frame_id!r} must be single-channel")
    return arr.astype(np.float32) / 1000.0


def load_seg(ds: Dataset, frame_id: str) -> np.ndarray:
    arr = read_png(ds.path("seg", frame_id))
    if arr.ndim != 2:
        raise UivnavError(f"seg image of frame {frame_id!r} must be single-channel")
    return arr.astype(np.uint8)


def load_rgb(ds: Dataset, frame_id: str) -> np.ndarray:
    arr = read_png(ds.path("rgb", frame_id))
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    return np.ascontiguousarray(arr[..., :3]).astype(np.uint8)


def load_ir(
    ds: Dataset, frame_id: str, max_depth_m: float | None = None, cmap: str = DEFAULT_CMAP
) -> np.ndarray:
    """The IR a labeller sees: ir/ when the folder has it, else Algorithm 1 on depth + seg
    (depth scale: ``max_depth_m``, else frames.csv's ``max_range_m``, else 20 m)."""
    if ds.ir_dir:
        arr = read_png(ds.path("ir", frame_id))
        if arr.ndim != 3 or arr.shape[2] < 3:
            raise UivnavError(f"IR image of frame {frame_id!r} must be RGB, got shape {arr.shape}")
        return np.ascontiguousarray(arr[..., :3]).astype(np.uint8)
    depth, seg = load_depth(ds, frame_id), load_seg(ds, frame_id)
    if depth.shape != seg.shape:
        raise UivnavError(
            f"frame {frame_id!r}: depth {depth.shape} and seg {seg.shape} differ in size"
        )
    scale = max_depth_m or ds.max_depth_m or 20.0
    return segdepth(depth, seg, scale, cmap)
