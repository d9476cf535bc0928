"""The independent renderer's validation set (Blender Cycles) and obstacle-depth metrics."""

import math
import sys

import numpy as np
import pytest

from uivnav.errors import UivnavError
from uivnav.perception.blender import BlenderConfig, draw_pose, draw_scene, render_blender
from uivnav.perception.infer import ObstacleDepthMetrics


def test_config_rejects_bad_values():
    for bad in ({"scenes": 0}, {"samples": 0}, {"hfov_deg": float("nan")},
                {"max_range_m": float("inf")}, {"width": 4}):  # fmt: skip
        with pytest.raises(UivnavError):
            BlenderConfig(**bad)


def test_scenes_and_poses_are_seeded_and_keep_clear_of_obstacles():
    assert draw_scene(0, 3) == draw_scene(0, 3) and draw_scene(0, 3) != draw_scene(1, 3)
    for i in range(6):
        spec = draw_scene(0, i)
        assert 1 <= len(spec.beds) <= 3 and spec.pillars
        for j in range(10):
            x, y, z, _h, _p = draw_pose(spec, 0, i, j)
            assert 1.2 <= z <= 4.5
            for px, py, r in spec.pillars + spec.blocks:
                assert math.hypot(x - px, y - py) > r


def test_missing_bpy_is_a_one_line_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "bpy", None)  # import bpy → ImportError
    with pytest.raises(UivnavError, match="pip install --no-deps bpy=="):
        render_blender(BlenderConfig(out=str(tmp_path / "b"), scenes=1, frames=1))
    assert not (tmp_path / "b").exists()


def test_obstacle_metrics_hand_computed():
    m = ObstacleDepthMetrics(usable_range_m=10.0)
    gt = np.array([[2.0, 4.0, 5.0, 20.0]], np.float32)
    pred = np.array([[2.0, 6.0, 4.0, 1.0]], np.float32)
    seg = np.array([[2, 2, 2, 2]], np.uint8)  # the 20 m pixel is beyond the usable range
    m.add(pred, gt, seg == 2)
    m.add(pred, gt, np.zeros_like(seg) == 2)  # no obstacle pixels: nothing counted
    s = m.summary()
    assert s["pixels"] == 3
    assert s["abs_rel"] == pytest.approx((0 + 0.5 + 0.2) / 3)
    assert s["too_far"] == pytest.approx(1 / 3)  # 6 m for 4 m: farther than 1.25×
    bands = s["by_range_m"]  # true ranges 2 m (0–2 band, right-closed), 4 m (2–4) and 5 m
    assert list(bands) == ["0-2", "2-4", "4-7", "7-10"]
    assert bands["0-2"] == {"pixels": 1, "too_far": 0.0}
    assert bands["2-4"] == {"pixels": 1, "too_far": 1.0}
    assert bands["4-7"] == {"pixels": 1, "too_far": 0.0}
    assert bands["7-10"] == {"pixels": 0, "too_far": None}
    assert s["delta1"] == pytest.approx(1 / 3)  # 5 m for 4 m is 1.25×, not below


def test_ground_truth_obstacle_depth_is_exact(tiny_dataset):
    from uivnav.perception.infer import Perception, evaluate_perception

    res = evaluate_perception(Perception.ground_truth(), tiny_dataset, progress=False)
    assert res["obstacles"]["abs_rel"] == 0 and res["obstacles"]["too_far"] == 0


def test_blender_frame_matches_its_geometry(tmp_path):
    """One tiny Cycles frame: the folder format, and the cast sand depth equals the depth of a
    flat floor seen from the recorded pose (z-depth along the optical axis)."""
    pytest.importorskip("bpy")
    from uivnav.cli import main
    from uivnav.perception.dataset import FrameDataset

    argv = ["dataset", "--blender", "--out", str(tmp_path / "b"), "--scenes", "1", "--frames"]
    assert main([*argv, "1", "--width", "32", "--height", "24", "--samples", "1"]) == 0
    assert main([*argv, "1"]) == 2  # the folder exists: refused, never half-overwritten
    cfg = BlenderConfig()
    ds = FrameDataset(tmp_path / "b")
    rgb, depth, seg = ds.read(0)
    assert rgb.shape == (24, 32, 3) and rgb.std() > 0
    row = ds.frames.iloc[0]
    e = math.radians(row["pitch_deg"] - cfg.tilt_down_deg)  # the floor's depth needs no heading
    f = 16 / math.tan(math.radians(cfg.hfov_deg) / 2)
    v = -(np.arange(24) + 0.5 - 12) / f
    dz = (v * math.cos(e) + math.sin(e))[:, None].repeat(32, 1)  # up·v + forward, z-component
    with np.errstate(divide="ignore"):
        floor = np.where(dz < 0, row["z_m"] / -dz, np.inf)
    sand = (seg == 0) & (floor < cfg.max_range_m - 0.5)
    assert sand.sum() > 50
    np.testing.assert_allclose(depth[sand], floor[sand], atol=2e-3)  # mm PNG rounding
    assert set(np.unique(seg)) <= {0, 1, 2}
    assert not list(tmp_path.glob(".b.*"))  # the temporary folder is gone
