import math

import numpy as np
import pytest

from uivnav.actions import Action
from uivnav.errors import UivnavError
from uivnav.sim.vehicle import Pose, VehicleConfig, altitude, start_pose, step

CFG = VehicleConfig()


def test_straight_step_moves_one_metre(half_ooi_site):
    pose = start_pose(half_ooi_site)
    r = step(half_ooi_site, pose, Action(3, 3), CFG)
    assert not r.collided and not r.out_of_site
    assert r.pose.x == pytest.approx(pose.x + 1.0)
    assert r.pose.y == pytest.approx(pose.y)
    assert r.distance_m == pytest.approx(1.0)


def test_yaw_classes_turn_as_design_md_says(half_ooi_site):
    pose = start_pose(half_ooi_site)
    right = step(half_ooi_site, pose, Action(0, 3), CFG).pose
    left = step(half_ooi_site, pose, Action(6, 3), CFG).pose
    assert right.heading == pytest.approx(2 * math.pi - math.radians(15))  # clockwise
    assert left.heading == pytest.approx(math.radians(15))
    assert right.y < pose.y < left.y


def test_pitch_is_clamped_and_changes_altitude(half_ooi_site):
    pose = start_pose(half_ooi_site)
    for _ in range(5):
        pose = step(half_ooi_site, pose, Action(3, 0), CFG).pose  # 15° up each period
    assert pose.pitch == pytest.approx(math.radians(CFG.max_pitch_deg))
    assert altitude(half_ooi_site, pose) > 5.0


def test_obstacle_collision_is_detected_and_stops(half_ooi_site):
    pose = Pose(13.5, 2.0, 5.0, 0.0, 0.0)  # 0.5 m west of the obstacle block, which is 8 m tall
    r = step(half_ooi_site, pose, Action(3, 3), CFG)
    assert r.collided and not r.out_of_site
    assert r.pose.x < 14.0


def test_seabed_collision_when_diving(half_ooi_site):
    pose = Pose(2.0, 2.0, 0.3, 0.0, math.radians(-30))
    r = step(half_ooi_site, pose, Action(3, 3), CFG)
    assert r.collided


def test_leaving_the_site_is_reported_and_the_vehicle_flies_on_over_sand(half_ooi_site):
    r = step(half_ooi_site, Pose(19.6, 7.0, 5.0, 0.0, 0.0), Action(3, 3), CFG)
    assert r.out_of_site and not r.collided
    assert r.pose.x == pytest.approx(19.6 + CFG.step_length_m)  # no stop at the map edge
    ground = half_ooi_site.relief[half_ooi_site.cell(19.9, 7.0)]
    assert half_ooi_site.surface_height(30.0, 7.0) == pytest.approx(ground)  # sand out there
    assert half_ooi_site.class_at(30.0, 7.0) == 0 and half_ooi_site.class_at(19.9, 7.0) == 1


def test_step_is_deterministic(half_ooi_site):
    a = step(half_ooi_site, start_pose(half_ooi_site), Action(1, 4), CFG)
    b = step(half_ooi_site, start_pose(half_ooi_site), Action(1, 4), CFG)
    np.testing.assert_array_equal(a.path, b.path)


def test_bad_config_rejected():
    from uivnav.errors import UivnavError

    with pytest.raises(UivnavError, match="speed_mps"):
        VehicleConfig(speed_mps=0)


def test_a_current_carries_a_stopped_vehicle_and_is_swept_for_collisions(half_ooi_site):
    from uivnav.sim.vehicle import Drift, DriftConfig

    rng = np.random.default_rng(0)
    east = Drift((0.5, 0.0), 1.0, 0.0, rng)  # 0.5 m/s east, true speed, no heading error
    stopped = Pose(2.0, 7.0, 5.0, math.pi / 2, 0.0, 0.0)
    r = step(half_ooi_site, stopped, Action(3, 3, surge=0.0), CFG, east)
    assert r.pose.x == pytest.approx(2.0 + 0.5 * CFG.period_s) and r.pose.y == pytest.approx(7.0)
    assert len(r.path) > 10  # swept in short sub-steps, not one jump
    near_block = Pose(13.5, 2.0, 0.5, math.pi / 2, 0.0, 0.0)  # obstacle block at x 14–16 m
    assert step(half_ooi_site, near_block, Action(3, 3, surge=0.0), CFG, east).collided
    drawn = DriftConfig(current_mps=0.2, speed_error=0.1, heading_noise_deg=2.0).draw(rng)
    assert math.hypot(*drawn.current) == pytest.approx(0.2) and 0.9 <= drawn.speed_factor <= 1.1
    assert DriftConfig().active is False


@pytest.mark.parametrize("bad", [{"current_mps": -0.1}, {"speed_error": float("nan")}])
def test_bad_drift_is_refused(bad):
    from uivnav.errors import UivnavError
    from uivnav.sim.vehicle import DriftConfig

    with pytest.raises(UivnavError, match="must be a number"):
        DriftConfig(**bad)


def test_the_standard_frame_climbs_level_the_heavy_frame_pitches(half_ooi_site):
    """Two periods of 5° up each: the same path for both frames, but only the Heavy one's body
    (and camera) pitches; the standard frame's classes steer its path's angle."""
    poses = {}
    for frame in ("heavy", "standard"):
        cfg = VehicleConfig(frame=frame)
        pose = start_pose(half_ooi_site)
        for _ in range(2):
            pose = step(half_ooi_site, pose, Action(3, 2), cfg).pose
        poses[frame] = pose
    heavy, standard = poses["heavy"], poses["standard"]
    assert heavy.pitch == pytest.approx(math.radians(10.0)) and heavy.path_pitch is None
    assert standard.pitch == 0.0 and standard.path_pitch == pytest.approx(math.radians(10.0))
    assert standard.steered_pitch == heavy.steered_pitch
    assert (standard.x, standard.y, standard.z) == pytest.approx((heavy.x, heavy.y, heavy.z))
    with pytest.raises(UivnavError, match="frame must be one of"):
        VehicleConfig(frame="vectored")
