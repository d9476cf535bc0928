"""The dataset folder (docs/design.md): which file holds what.

A dataset folder holds ``frames.csv`` (one row per frame), ``labels.csv`` (labels, append-only)
and per frame ``rgb/NAME``, ``depth/NAME``, ``seg/NAME`` and optionally ``ir/NAME``. NAME is
``{id:06d}.png`` for an all-digit frame id (as ``uivnav dataset`` writes them) and ``<id>.png``
otherwise. A frame id is 1–128 letters, digits, ``_ . -`` starting with a letter or digit, so an
id read from a CSV file can never name a path outside the folder.

An IR folder made by ``uivnav ir`` ends with ``stamp.json``, written after every image: the
frames it holds (their count and the SHA-256 of their file names, in order) and what made them
(source, nets, depth scale, colormap). A folder without one is unfinished or predates stamps;
one whose frames differ from frames.csv is stale (the dataset grew since).
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError
from uivnav.files import save_png, write_text
from uivnav.io.images import write_depth

FRAMES_CSV = "frames.csv"
LABELS_FILE = "labels.csv"
IMAGE_KINDS = ("rgb", "depth", "seg", "ir")
IR_STAMP = "stamp.json"
IR_STAMP_KIND = "uivnav-ir"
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


def _frame_names(frame_ids: Iterable[str | int]) -> list[str]:
    """The image file names of ``frame_ids``, in order, each once."""
    return list(dict.fromkeys(frame_file_name(fid) for fid in frame_ids))


def _names_sha256(names: list[str]) -> str:
    return hashlib.sha256("\n".join(names).encode()).hexdigest()


def write_ir_stamp(
    folder: str | Path, frame_ids: Iterable[str | int], made_by: dict, partial: bool = False
) -> Path:
    """Write ``folder/stamp.json`` atomically, after every image of ``frame_ids`` is in
    ``folder``: their count and digest, and ``made_by`` (what made the images). ``partial``:
    the folder holds the IR of these frames only (DAgger's as-flown IR; the other frames' IR
    is built from depth/ and seg/), listed by name."""
    names = _frame_names(frame_ids)
    doc = {
        "kind": IR_STAMP_KIND,
        "frames": len(names),
        "frames_sha256": _names_sha256(names),
        "made_by": made_by,
    }
    if partial:
        doc.update(partial=True, frame_names=names)
    return write_text(Path(folder) / IR_STAMP, json.dumps(doc, indent=2) + "\n")


def read_ir_stamp(folder: str | Path) -> dict:
    """``folder/stamp.json``; a missing or malformed stamp is a UivnavError saying so."""
    path = Path(folder) / IR_STAMP
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UivnavError(f"{path.parent} has no {IR_STAMP}: not a finished `uivnav ir`") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UivnavError(f"cannot read {path} ({exc})") from None
    if not (
        isinstance(doc, dict)
        and doc.get("kind") == IR_STAMP_KIND
        and isinstance(doc.get("frames"), int)
        and isinstance(doc.get("frames_sha256"), str)
    ):
        raise UivnavError(f"{path} is not an IR folder's stamp")
    return doc


def ir_folder_problem(folder: str | Path, frame_ids: Iterable[str | int]) -> str | None:
    """Why ``folder`` is not the finished IR of exactly ``frame_ids`` (frames.csv's) — or, for
    a partial stamp, of the frames it lists, all in frames.csv — or None: no stamp, a stamp
    for other frames, or images missing."""
    folder = Path(folder)
    names = _frame_names(frame_ids)
    try:
        stamp = read_ir_stamp(folder)
    except UivnavError as exc:
        return str(exc)
    if stamp.get("partial"):
        listed = stamp.get("frame_names")
        if (
            not isinstance(listed, list)
            or not all(isinstance(n, str) for n in listed)
            or _names_sha256(listed) != stamp["frames_sha256"]
        ):
            return f"{folder}/{IR_STAMP} lists its frames wrongly"
        unknown = sorted(set(listed) - set(names))
        if unknown:
            return f"{folder} holds the IR of {unknown[0]}, which frames.csv does not list"
        names = listed
    elif stamp["frames"] != len(names):
        return f"{folder} holds the IR of {stamp['frames']} frames, frames.csv has {len(names)}"
    if stamp["frames_sha256"] != _names_sha256(names):
        return f"{folder} holds the IR of other frames than frames.csv lists"
    missing = [n for n in names if not (folder / n).is_file()]
    if missing:
        more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
        return f"{folder} lacks {missing[0]}{more}"
    return None
