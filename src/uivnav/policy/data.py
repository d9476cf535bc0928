"""Policy training data: labelled IR frames from a dataset folder (DESIGN.md), flip augmentation.

Each labelled frame's IR is read from ``ir/NAME`` when the folder has it (IR made from the
perception nets' outputs, as the labeller saw it); otherwise it is built with Algorithm 1 from
``depth/NAME`` (16-bit millimetres) and ``seg/NAME``, using the policy's IR colormap and depth
scale (file names and codecs: :mod:`uivnav.io`). Labels are the ones in force in labels.csv
(:mod:`uivnav.io.labels`: per annotator and frame the latest row, retractions honoured).

The validation split holds out whole worlds (the ``world`` column of frames.csv) when there
are several, so neighbouring frames of one trajectory never sit on both sides of the split.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from uivnav.actions import N_CLASSES, mirror_yaw_class
from uivnav.errors import UivnavError
from uivnav.io.frames import read_frames
from uivnav.io.images import read_depth, read_ir, read_seg
from uivnav.io.labels import label_table
from uivnav.io.layout import FRAMES_CSV, LABELS_FILE, frame_file_name, frame_path
from uivnav.perception.ir import segdepth
from uivnav.policy.model import IRSpec

MIRROR_YAW = torch.tensor([mirror_yaw_class(c) for c in range(N_CLASSES)])


@dataclass
class PolicyData:
    """IR frames ``uint8 (N, H, W, 3)`` with their yaw/pitch classes and ids; ``attitude``: the
    vehicle's pitch at each frame, radians (``frames.csv`` ``pitch_deg``; NaN where unknown)."""

    ir: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    frame_ids: np.ndarray
    groups: np.ndarray
    attitude: np.ndarray

    def __len__(self) -> int:
        return len(self.yaw)

    def subset(self, idx: np.ndarray) -> PolicyData:
        return PolicyData(
            self.ir[idx], self.yaw[idx], self.pitch[idx], self.frame_ids[idx], self.groups[idx],
            self.attitude[idx],
        )  # fmt: skip


def frame_ir(root: Path, frame_id: str, ir_spec: IRSpec) -> np.ndarray:
    """The IR of one frame: ir/ if present, else Algorithm 1 on depth/ + seg/."""
    ir_path = frame_path(root, "ir", frame_id)
    if ir_path.is_file():
        return read_ir(ir_path)
    depth_path, seg_path = frame_path(root, "depth", frame_id), frame_path(root, "seg", frame_id)
    if not (depth_path.is_file() and seg_path.is_file()):
        name = frame_file_name(frame_id)
        raise UivnavError(
            f"dataset {str(root)!r}: frame {frame_id!r} has neither ir/{name} nor depth/ and "
            "seg/ images"
        )
    depth, seg = read_depth(depth_path), read_seg(seg_path)
    if depth.shape != seg.shape:
        raise UivnavError(
            f"dataset {str(root)!r}: frame {frame_id!r}: depth {depth.shape} and seg "
            f"{seg.shape} differ in size"
        )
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
    labels = label_table(root, annotator)
    if labels.empty:
        who = f" by annotator {annotator!r}" if annotator else ""
        raise UivnavError(f"{str(root / LABELS_FILE)!r} has no labels in force{who}")
    ids = [str(fid) for fid in labels["frame_id"]]
    groups = np.array(ids)
    attitude = np.full(len(ids), np.nan, np.float32)
    if (root / FRAMES_CSV).is_file():
        frames = read_frames(root).drop_duplicates("frame_id", keep="last").set_index("frame_id")
        if "world" in frames.columns:
            groups = frames["world"].reindex(ids).fillna("?").astype(str).to_numpy()
        if "pitch_deg" in frames.columns:
            deg = frames["pitch_deg"].reindex(ids).to_numpy(np.float64)
            attitude = np.radians(deg).astype(np.float32)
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
        attitude,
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
