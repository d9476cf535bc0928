"""The frames of a dataset folder (docs/design.md) as a labeller sees them.

The folder, frames.csv and the image codecs are :mod:`uivnav.io`'s. The IR shown to a labeller
is ``ir/NAME`` when the folder has an ``ir/`` folder, else Algorithm 1
(:func:`uivnav.perception.ir.segdepth`) on depth and seg, with depth scaled by the
``max_range_m`` column of frames.csv when it has one (as ``uivnav ir`` does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError
from uivnav.io.frames import read_frames
from uivnav.io.images import read_depth, read_ir, read_rgb, read_seg
from uivnav.io.layout import frame_file_name, frame_path
from uivnav.perception.ir import DEFAULT_CMAP, segdepth


@dataclass
class Dataset:
    """The labellable frames of a dataset folder, in frames.csv order."""

    root: Path
    frame_ids: list[str]
    columns: dict[str, dict] = field(default_factory=dict)  # frame_id -> frames.csv row
    problems: list[str] = field(default_factory=list)
    ir_dir: bool = False
    max_depth_m: float | None = None  # the largest max_range_m of frames.csv, if it has one

    def __len__(self) -> int:
        return len(self.frame_ids)

    def path(self, kind: str, frame_id: str) -> Path:
        return frame_path(self.root, kind, frame_id)


def open_dataset(root: str | Path, need: tuple[str, ...] = ("ir",)) -> Dataset:
    """Open a dataset folder; frames whose images are missing are left out and reported.

    ``need`` names what each frame must have: ``ir`` (ir/ or depth/+seg/), ``depth``, ``seg``,
    ``rgb``. A folder without frames.csv, with a malformed one, or without any usable frame is
    a UivnavError.
    """
    root = Path(root)
    table = read_frames(root)
    ir_dir = (root / "ir").is_dir()
    ds = Dataset(root, [], ir_dir=ir_dir)
    kinds = []
    for kind in need:
        kinds += (["ir"] if ir_dir else ["depth", "seg"]) if kind == "ir" else [kind]
    kinds = list(dict.fromkeys(kinds))
    for row in table.to_dict("records"):
        fid = row["frame_id"]
        if fid in ds.columns:
            continue
        missing = [k for k in kinds if not ds.path(k, fid).is_file()]
        if missing:
            names = ", ".join(f"{k}/{frame_file_name(fid)}" for k in missing)
            ds.problems.append(f"frame {fid}: missing {names}")
            continue
        ds.frame_ids.append(fid)
        ds.columns[fid] = row
    ranges = [as_float(r.get("max_range_m")) for r in ds.columns.values()]
    ranges = [v for v in ranges if v is not None]
    ds.max_depth_m = max(ranges) if ranges else None
    if not ds.frame_ids:
        detail = f" ({ds.problems[0]}{' …' if len(ds.problems) > 1 else ''})" if ds.problems else ""
        raise UivnavError(f"dataset folder {str(root)!r} has no usable frames{detail}")
    return ds


def as_float(value) -> float | None:
    """A frames.csv value as a float; None when it is missing or empty."""
    if value is None or value == "":
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def load_depth(ds: Dataset, frame_id: str) -> np.ndarray:
    """Depth in metres (float32) from the 16-bit millimetre PNG."""
    return read_depth(ds.path("depth", frame_id))


def load_seg(ds: Dataset, frame_id: str) -> np.ndarray:
    return read_seg(ds.path("seg", frame_id))


def load_rgb(ds: Dataset, frame_id: str) -> np.ndarray:
    return read_rgb(ds.path("rgb", frame_id))


def load_ir(
    ds: Dataset, frame_id: str, max_depth_m: float | None = None, cmap: str = DEFAULT_CMAP
) -> np.ndarray:
    """The IR a labeller sees: ir/ when the folder has it, else Algorithm 1 on depth + seg
    (depth scale: ``max_depth_m``, else frames.csv's ``max_range_m``, else 20 m)."""
    if ds.ir_dir:
        return read_ir(ds.path("ir", frame_id))
    depth, seg = load_depth(ds, frame_id), load_seg(ds, frame_id)
    if depth.shape != seg.shape:
        raise UivnavError(
            f"frame {frame_id!r}: depth {depth.shape} and seg {seg.shape} differ in size"
        )
    scale = max_depth_m or ds.max_depth_m or 20.0
    return segdepth(depth, seg, scale, cmap)
