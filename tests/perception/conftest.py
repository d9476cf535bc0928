"""Synthetic perception data: tiny frames whose depth and OOI mask are learnable from colour."""

import numpy as np
import pytest
import torch

from uivnav.perception.train import Tensors


def _synthetic(n: int, task: str, h: int = 24, w: int = 32, seed: int = 0) -> Tensors:
    """Depth rises towards the top of the frame (a tilted seabed) and hazes the colour blue;
    OOI discs are reddish."""
    rng = np.random.default_rng(seed)
    rows = np.linspace(1.0, 0.0, h, dtype=np.float32)[:, None].repeat(w, 1)
    yy, xx = np.mgrid[:h, :w]
    rgbs, targets, sites = [], [], []
    for i in range(n):
        alt = rng.uniform(2.0, 6.0)
        depth = alt * (1.0 + 2.0 * rows)
        mask = np.zeros((h, w), np.uint8)
        for _ in range(rng.integers(1, 4)):
            cy, cx, r = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(2, 6)
            mask[(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = 1
        haze = np.clip(depth / 20.0, 0, 1)
        base = np.stack([0.6 - 0.5 * haze, 0.5 - 0.2 * haze, 0.3 + 0.5 * haze], -1)
        base[mask == 1, 0] += 0.35
        base += rng.normal(0, 0.02, base.shape)
        rgbs.append(np.clip(base * 255, 0, 255).astype(np.uint8))
        targets.append(depth.astype(np.float32) if task == "depth" else mask)
        sites.append(f"site{i % 4}")
    rgb = torch.from_numpy(np.stack(rgbs)).permute(0, 3, 1, 2).contiguous()
    return Tensors(rgb, torch.from_numpy(np.stack(targets))[:, None], sites)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _tiny_dataset_config(out, **kw):
    from uivnav.perception.dataset import DatasetConfig

    base = dict(out=str(out), sites=3, frames=3, width=32, height=24, site_size_m=(12.0, 9.0))
    return DatasetConfig(**{**base, "seed": 1, "progress": False, **kw})


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """3 procedural sites × 3 frames of 32×24 px (read-only: copy before changing it)."""
    from uivnav.perception.dataset import make_dataset

    return make_dataset(_tiny_dataset_config(tmp_path_factory.mktemp("tiny_dataset")))


@pytest.fixture
def synthetic():
    """``synthetic(n, task, h=24, w=32, seed=0)`` → learnable :class:`Tensors`."""
    return _synthetic


@pytest.fixture
def dataset_config():
    """``dataset_config(out, **overrides)`` → the tiny_dataset's DatasetConfig."""
    return _tiny_dataset_config
