"""Policy training data: labelled IR frames from a dataset folder (DESIGN.md), flip augmentation.

Each labelled frame's IR is read from ``ir/<frame_id>.png`` when the folder has it (IR made
from the perception nets' outputs, as the labeller saw it); otherwise it is built with
Algorithm 1 from ``depth/<frame_id>.png`` (16-bit millimetres) and ``seg/<frame_id>.png``,
using the policy's IR colormap and depth scale. Labels are the ones in force in labels.csv
(:mod:`uivnav.label.labels`: per annotator and frame the latest row, retractions honoured).

The validation split holds out whole worlds (the ``world`` column of frames.csv) when there
are several, so neighbouring frames of one trajectory never sit on both sides of the split.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from PIL import Image
from tqdm import tqdm

from uivnav.actions import N_CLASSES, mirror_yaw_class
from uivnav.errors import UivnavError
from uivnav.label.labels import LABELS_FILE, live_labels
from uivnav.label.labels import read_labels as read_label_file
from uivnav.perception.ir import segdepth
from uivnav.policy.model import IRSpec

log = logging.getLogger(__name__)
MIRROR_YAW = torch.tensor([mirror_yaw_class(c) for c in range(N_CLASSES)])


@dataclass
class PolicyData:
    """IR frames ``uint8 (N, H, W, 3)`` with their yaw/pitch classes and ids."""

    ir: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    frame_ids: np.ndarray
    groups: np.ndarray

    def __len__(self) -> int:
        return len(self.yaw)

    def subset(self, idx: np.ndarray) -> PolicyData:
        return PolicyData(
            self.ir[idx], self.yaw[idx], self.pitch[idx], self.frame_ids[idx], self.groups[idx]
        )


def read_labels(root: Path, annotator: str | None = None) -> pd.DataFrame:
    """The labels in force (uivnav.label.labels): one row per annotator and frame, file order."""
    lf = read_label_file(root / LABELS_FILE)
    if lf.problems:
        log.warning(
            "%s: %d unreadable line(s) ignored, first: %s",
            root / LABELS_FILE,
            len(lf.problems),
            lf.problems[0],
        )
    rows = sorted(live_labels(lf.rows).values(), key=lambda r: r.line)
    if annotator is not None:
        rows = [r for r in rows if r.annotator == annotator]
    cols = ["frame_id", "yaw_class", "pitch_class", "annotator"]
    return pd.DataFrame([[getattr(r, c) for c in cols] for r in rows], columns=cols)


def frame_path(root: Path, kind: str, frame_id: str) -> Path:
    """``<kind>/<frame_id>.png``; numeric ids may also be stored zero-padded (``000042.png``)."""
    path = root / kind / f"{frame_id}.png"
    if not path.is_file() and frame_id.isdigit():
        padded = root / kind / f"{int(frame_id):06d}.png"
        if padded.is_file():
            return padded
    return path


def _read_png(path: Path) -> np.ndarray:
    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except (OSError, ValueError) as exc:
        raise UivnavError(f"cannot read image {str(path)!r} ({exc})") from exc


def frame_ir(root: Path, frame_id: str, ir_spec: IRSpec) -> np.ndarray:
    """The IR of one frame: ir/ if present, else Algorithm 1 on depth/ + seg/."""
    ir_path = frame_path(root, "ir", frame_id)
    if ir_path.is_file():
        ir = _read_png(ir_path)
        if ir.ndim != 3 or ir.shape[2] < 3 or ir.dtype != np.uint8:
            raise UivnavError(f"{str(ir_path)!r} is not an 8-bit RGB image (shape {ir.shape})")
        return np.ascontiguousarray(ir[..., :3])
    depth_path, seg_path = frame_path(root, "depth", frame_id), frame_path(root, "seg", frame_id)
    if not (depth_path.is_file() and seg_path.is_file()):
        raise UivnavError(
            f"dataset {str(root)!r}: frame {frame_id!r} has neither ir/{frame_id}.png nor "
            f"depth/ and seg/ images"
        )
    depth = _read_png(depth_path).astype(np.float32) / 1000.0
    seg = _read_png(seg_path)
    return segdepth(depth, seg, ir_spec.max_depth_m, ir_spec.cmap)


def load_dataset(
    root: str | Path,
    ir_spec: IRSpec | None = None,
    annotator: str | None = None,
    progress: bool = True,
) -> PolicyData:
    """Every label in force (of ``annotator``, or of all) with its frame's IR, file order.

    A frame labelled by several annotators gives one sample per annotator.
    """
    root = Path(root)
    if not root.is_dir():
        raise UivnavError(f"dataset folder {str(root)!r} does not exist")
    ir_spec = ir_spec or IRSpec()
    labels = read_labels(root, annotator)
    if labels.empty:
        who = f" by annotator {annotator!r}" if annotator else ""
        raise UivnavError(f"{str(root / LABELS_FILE)!r} has no labels in force{who}")
    ids = [str(fid) for fid in labels["frame_id"]]
    groups = np.array(ids)
    frames_csv = root / "frames.csv"
    if frames_csv.is_file():
        frames = pd.read_csv(frames_csv, dtype={"frame_id": str})
        if {"frame_id", "world"} <= set(frames.columns):
            world = frames.drop_duplicates("frame_id", keep="last").set_index("frame_id")["world"]
            groups = world.reindex(ids).fillna("?").astype(str).to_numpy()
    irs, cache = [], {}
    for fid in tqdm(ids, desc="load IR", unit="label", disable=not progress, leave=False):
        if fid not in cache:
            cache[fid] = frame_ir(root, fid, ir_spec)
        ir = cache[fid]
        if irs and ir.shape != irs[0].shape:
            raise UivnavError(
                f"dataset {str(root)!r}: frame {fid!r} is {ir.shape[1]}×{ir.shape[0]}, others are "
                f"{irs[0].shape[1]}×{irs[0].shape[0]}"
            )
        irs.append(ir)
    return PolicyData(
        np.stack(irs),
        labels["yaw_class"].to_numpy(np.int64),
        labels["pitch_class"].to_numpy(np.int64),
        np.array(ids),
        groups,
    )


def split(
    data: PolicyData, val_fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Train and validation indices; whole groups (worlds) go to validation when there are ≥ 3."""
    n = len(data)
    if n < 2:
        raise UivnavError(f"need at least 2 labelled frames to train and validate, got {n}")
    n_val = min(n - 1, max(1, round(val_fraction * n)))
    uniq = np.unique(data.groups)
    if len(uniq) >= 3:
        val_mask = np.zeros(n, bool)
        for g in rng.permutation(uniq):
            if val_mask.sum() >= n_val:
                break
            candidate = val_mask | (data.groups == g)
            if candidate.sum() < n:
                val_mask = candidate
        if 0 < val_mask.sum() < n:
            return np.flatnonzero(~val_mask), np.flatnonzero(val_mask)
    perm = rng.permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def flip_batch(
    ir: torch.Tensor, yaw: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror the frames where ``mask`` (NHWC, left↔right) and their yaw classes with them."""
    ir = torch.where(mask[:, None, None, None], ir.flip(2), ir)
    yaw = torch.where(mask, MIRROR_YAW.to(yaw.device)[yaw], yaw)
    return ir, yaw
