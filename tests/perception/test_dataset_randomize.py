"""Randomized perception datasets (issue #23): seeded, recorded in frames.csv, off by default."""

import hashlib
import math

import numpy as np
import pytest

from uivnav.errors import UivnavError
from uivnav.io.frames import read_frames
from uivnav.perception.dataset import DatasetConfig, dr_columns, make_dataset


def _cfg(out, **kw):
    base = dict(out=str(out), sites=2, frames=2, width=64, height=48, site_size_m=(12.0, 9.0))
    return DatasetConfig(**{**base, "seed": 4, "progress": False, **kw})


def _digests(root) -> list[str]:
    return [hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.glob("rgb/*.png"))]


@pytest.fixture(scope="module")
def randomized(tmp_path_factory):
    return make_dataset(
        _cfg(tmp_path_factory.mktemp("dr") / "a", randomize=True, randomize_share=1.0)
    )


def test_randomized_dataset_is_seeded(tmp_path, randomized):
    again = make_dataset(_cfg(tmp_path / "b", randomize=True, randomize_share=1.0))
    assert _digests(again) == _digests(randomized)
    other = make_dataset(_cfg(tmp_path / "c", randomize=True, randomize_share=1.0, seed=5))
    assert set(_digests(other)).isdisjoint(_digests(randomized))


def test_parameters_are_recorded_and_read_back(randomized):
    df = read_frames(randomized, integer_ids=True)
    assert set(dr_columns()) <= set(df.columns)
    assert (df["dr_on"] == 1.0).all()
    for col in dr_columns():
        assert df[col].dtype == np.float64 and df[col].map(math.isfinite).all(), col
    # per-site parameters repeat within a site, per-frame ones differ
    per_site = df.groupby("world")
    assert (per_site["dr_sand_r"].nunique() == 1).all()
    assert (per_site["dr_noise_seed"].nunique() == 2).all()
    assert df["dr_texture_seed"].map(float.is_integer).all()  # seeds are written exactly
    assert (df["water"].str.startswith("dr_")).all()


def test_randomization_off_renders_as_before(tmp_path):
    plain = make_dataset(_cfg(tmp_path / "plain"))
    none = make_dataset(_cfg(tmp_path / "none", randomize=True, randomize_share=0.0))
    assert _digests(plain) == _digests(none)
    cols = read_frames(plain).columns
    assert not any(c.startswith("dr_") for c in cols)
    df = read_frames(none)
    assert (df["dr_on"] == 0.0).all() and df["dr_sand_r"].isna().all()


@pytest.mark.parametrize(
    "bad",
    [
        {"randomize": "yes"},
        {"randomize_share": float("nan")},
        {"randomize_share": 1.5},
        {"randomize_share": -0.1},
        {"pillars": (3, 1)},
        {"pillars": (0, 100)},
    ],
)
def test_bad_randomization_config(tmp_path, bad):
    with pytest.raises(UivnavError):
        _cfg(tmp_path, **bad)
