"""The dataset folder (docs/design.md): which file holds what.

A dataset folder holds ``frames.csv`` (one row per frame), ``labels.csv`` (labels, append-only)
and per frame ``rgb/NAME``, ``depth/NAME``, ``seg/NAME`` and optionally ``ir/NAME``. NAME is
``{id:06d}.png`` for an all-digit frame id (as ``uivnav dataset`` writes them) and ``<id>.png``
otherwise. A frame id is 1–128 letters, digits, ``_ . -`` starting with a letter or digit, so an
id read from a CSV file can never name a path outside the folder.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError
from uivnav.files import save_png
from uivnav.io.images import write_depth

FRAMES_CSV = "frames.csv"
LABELS_FILE = "labels.csv"
IMAGE_KINDS = ("rgb", "depth", "seg", "ir")
_FRAME_ID_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")


def frame_id_problem(frame_id) -> str | None:
    """Why ``frame_id`` is not a valid frame id, or None when it is."""
    if not isinstance(frame_id, str) or not _FRAME_ID_RE.fullmatch(frame_id):
        return (
            f"frame id {frame_id!r} is not valid (1-128 letters, digits or _ . -, starting with "
            "a letter or digit)"
        )
    return None


def check_frame_id(frame_id) -> str:
    """``frame_id`` if it is a valid frame id, else a UivnavError saying why."""
    problem = frame_id_problem(frame_id)
    if problem:
        raise UivnavError(problem)
    return frame_id


def frame_file_name(frame_id: str | int) -> str:
    """The image file name of a frame id: ``{id:06d}.png`` for all-digit ids, else ``<id>.png``."""
    fid = check_frame_id(str(frame_id))
    return f"{int(fid):06d}.png" if fid.isdigit() else f"{fid}.png"


def frame_path(root: str | Path, kind: str, frame_id: str | int) -> Path:
    """``root/kind/NAME`` of a frame's image (``kind``: rgb, depth, seg, ir or another IR
    folder)."""
    if not kind or "/" in kind or kind in (".", ".."):
        raise UivnavError(f"image folder {kind!r} must be a plain folder name like {IMAGE_KINDS}")
    return Path(root) / kind / frame_file_name(frame_id)


def write_frame(root: str | Path, frame_id: str | int, rgb, depth, seg, ir=None) -> None:
    """Write one frame's PNGs atomically (depth in metres, stored as 16-bit millimetres)."""
    write_depth(depth, frame_path(root, "depth", frame_id))
    save_png(np.ascontiguousarray(rgb, np.uint8), frame_path(root, "rgb", frame_id))
    save_png(np.ascontiguousarray(seg, np.uint8), frame_path(root, "seg", frame_id))
    if ir is not None:
        save_png(np.ascontiguousarray(ir, np.uint8), frame_path(root, "ir", frame_id))


def make_folders(root: str | Path, kinds: tuple[str, ...] = ("rgb", "depth", "seg")) -> Path:
    """Create the dataset folder and its image folders ``kinds``."""
    root = Path(root)
    try:
        for kind in kinds:
            (root / kind).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UivnavError(f"cannot create dataset folder {str(root)!r} ({exc.strerror})") from None
    return root
