"""Tiny synthetic policy datasets: "turn towards the coloured half", "climb when it is near"."""

from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image

from uivnav.label.labels import append_labels, make_label
from uivnav.perception.ir import segdepth

H, W = 24, 32


def rule_frame(rng: np.random.Generator, left: bool, near: bool):
    """Depth + seg of one frame: OOI fills the left or right half; near frames are ~3 m away."""
    depth = rng.uniform(2.0, 4.0, (H, W)) if near else rng.uniform(10.0, 14.0, (H, W))
    seg = np.zeros((H, W), np.uint8)
    if left:
        seg[:, : W // 2] = 1
    else:
        seg[:, W // 2 :] = 1
    seg[rng.random((H, W)) < 0.05] = 2
    yaw = 5 if left else 1  # 10° left / 10° right: towards the OOI
    pitch = 1 if near else 4  # climb away from near things, else descend a little
    return depth.astype(np.float32), seg, yaw, pitch


def write_rule_dataset(
    root: Path, n: int, seed: int = 0, ir_every: int = 0, worlds: int = 4, levelling=False
):
    """A DESIGN.md dataset folder: depth/ + seg/ (+ ir/ for every ``ir_every``-th frame).
    ``levelling``: frames.csv gives each frame a pitch of ±10° and its pitch label levels it
    (nose up → 5° down, class 4), which the IR does not show: only the attitude tells."""
    rng = np.random.default_rng(seed)
    for sub in ("depth", "seg", "ir"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    frames, labels = [], []
    for i in range(n):
        fid = f"{i:06d}"
        depth, seg, yaw, pitch = rule_frame(rng, bool(rng.random() < 0.5), bool(rng.random() < 0.5))
        Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(
            root / "depth" / f"{fid}.png"
        )
        Image.fromarray(seg).save(root / "seg" / f"{fid}.png")
        if ir_every and i % ir_every == 0:
            Image.fromarray(segdepth(depth, seg)).save(root / "ir" / f"{fid}.png")
        row = {"frame_id": fid, "world": f"w{i % worlds}", "seed": seed, "width": W, "height": H}
        if levelling:
            up = bool(rng.random() < 0.5)
            row["pitch_deg"], pitch = (10.0, 4) if up else (-10.0, 2)
        frames.append(row)
        labels.append(make_label(fid, yaw, pitch, "expert", "rule"))
    pd.DataFrame(frames).to_csv(root / "frames.csv", index=False)
    append_labels(root / "labels.csv", labels)
    return root
