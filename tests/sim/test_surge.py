"""Surge as a command: braking at the surge limit, turning in place, the yaw-rate limit."""

import math

import numpy as np
import pytest

from uivnav.actions import HOLD, STOP, Action
from uivnav.errors import UivnavError
from uivnav.sim.vehicle import Pose, VehicleConfig, step, surge_profile
from uivnav.sim.world import SiteMap, StartPose


def _flat(size=40):
    return SiteMap(
        "flat", np.zeros((size, size), np.uint8), 1.0, start=StartPose(5.0, 20.0, 0.0, 3.0)
    )


@pytest.mark.parametrize("bad", [math.nan, -0.1, 1.5, True, "1"])
def test_action_rejects_bad_surge(bad):
    with pytest.raises(UivnavError, match="surge"):
        Action(3, 3, bad)


def test_action_keeps_two_policy_columns_and_cruises_by_default():
    a = Action(1, 5)
    assert a.surge == 1.0 and a == HOLD.__class__(1, 5, 1.0)
    assert a.as_array().tolist() == [1, 5]
    assert Action.from_array([1, 5], 0.5).surge == 0.5


def test_vehicle_config_rejects_bad_limits():
    for kw in ({"max_yaw_rate_dps": math.nan}, {"surge_accel_mps2": 0.0}):
        with pytest.raises(UivnavError):
            VehicleConfig(**kw)


def test_surge_profile_brakes_in_stopping_distance():
    cfg = VehicleConfig()
    run, end = surge_profile(0.5, 0.0, 2.0, 0.25)
    assert end == 0.0 and run == pytest.approx(cfg.stopping_distance_m) == pytest.approx(0.5)
    assert surge_profile(0.5, 0.5, 2.0, 0.25) == (1.0, 0.5)
    run, end = surge_profile(0.0, 0.5, 2.0, 0.25)
    assert end == 0.5 and run == pytest.approx(0.5)


def test_stop_brakes_then_turns_in_place():
    site, cfg = _flat(), VehicleConfig()
    pose = Pose(5.0, 20.0, 3.0)
    moving = step(site, pose, STOP, cfg)
    assert moving.distance_m == pytest.approx(0.5, abs=1e-6)  # cannot stop at once
    assert moving.pose.surge_mps == 0.0
    turned = step(site, moving.pose, Action(0, 3, 0.0), cfg)
    assert turned.distance_m == 0.0
    assert (turned.pose.x, turned.pose.y) == (moving.pose.x, moving.pose.y)
    assert turned.pose.heading == pytest.approx(2 * math.pi - math.radians(15))
    again = step(site, turned.pose, HOLD, cfg)  # accelerating back to cruise
    assert again.distance_m == pytest.approx(0.5) and again.pose.surge_mps == 0.5


def test_yaw_rate_limit_clips_the_turn():
    cfg = VehicleConfig(max_yaw_rate_dps=2.0)  # 4° in a 2 s period
    res = step(_flat(), Pose(5.0, 20.0, 3.0), Action(6, 3), cfg)
    assert res.pose.heading == pytest.approx(math.radians(4.0))
