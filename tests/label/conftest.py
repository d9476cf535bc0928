"""Tiny hand-made dataset folders (DESIGN.md format) for the labelling tests."""

import csv

import numpy as np
import pytest
from PIL import Image

W, H = 32, 24


def write_dataset(root, n=5, corrupt=(), with_ir=False, int_ids=False):
    """``n`` frames s0_f000.. of W×H: a sand gradient with an OOI square that moves right.

    ``int_ids``: ids 0, 1, … with files named ``000000.png`` as ``uivnav dataset`` writes them.
    """
    for sub in ("rgb", "depth", "seg") + (("ir",) if with_ir else ()):
        (root / sub).mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(n):
        fid = str(i) if int_ids else f"s0_f{i:03d}"
        name = f"{i:06d}.png" if int_ids else f"{fid}.png"
        depth = np.tile(np.linspace(20.0, 3.0, H, dtype=np.float32)[:, None], (1, W))
        seg = np.zeros((H, W), np.uint8)
        seg[8:16, 2 + 4 * i : 10 + 4 * i] = 1
        seg[:3, -4:] = 2
        rgb = np.zeros((H, W, 3), np.uint8)
        rgb[..., 2] = 120
        rgb[seg == 1] = (200, 180, 90)
        Image.fromarray(rgb).save(root / "rgb" / name)
        Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(root / "depth" / name)
        Image.fromarray(seg).save(root / "seg" / name)
        if with_ir:
            Image.fromarray(rgb[..., ::-1].copy()).save(root / "ir" / name)
        rows.append({"frame_id": fid, "world": "w0", "seed": 0, "pitch_deg": 0.0})
    for i in corrupt:
        name = f"{i:06d}.png" if int_ids else f"s0_f{i:03d}.png"
        (root / ("ir" if with_ir else "depth") / name).write_bytes(b"\x89PNG broken")
    with (root / "frames.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return root


@pytest.fixture
def make_dataset():
    """The :func:`write_dataset` factory."""
    return write_dataset


@pytest.fixture
def dataset(tmp_path):
    return write_dataset(tmp_path / "ds")
