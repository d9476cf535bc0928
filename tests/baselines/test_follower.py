"""The waypoint follower: same turn limits as everyone, tracks lanes, holds altitude."""

import math

import numpy as np
import pytest

from uivnav.actions import ActionTable
from uivnav.baselines.follower import FollowerConfig, Polyline, WaypointFollower, turn_radius_m
from uivnav.errors import UivnavError
from uivnav.sim.rollout import fly
from uivnav.sim.vehicle import VehicleConfig
from uivnav.sim.world import SiteMap, StartPose


def open_site(width=40.0, height=30.0, altitude=5.0, heading=0.0) -> SiteMap:
    classes = np.zeros((int(height / 0.5), int(width / 0.5)), np.uint8)
    return SiteMap("open", classes, 0.5, start=StartPose(5.0, 5.0, heading, altitude))


def test_turn_radius_of_the_action_classes():
    assert turn_radius_m(VehicleConfig()) == pytest.approx(0.5 / math.sin(math.radians(7.5)))
    assert 3.8 < turn_radius_m(VehicleConfig()) < 3.9
    wide = VehicleConfig(actions=ActionTable(yaw_delta_deg=2.0))
    assert turn_radius_m(wide) > turn_radius_m(VehicleConfig())


def test_polyline_arc_length_and_projection():
    line = Polyline(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 0.0], [3.0, 4.0]]))
    assert line.length == pytest.approx(7.0)
    np.testing.assert_allclose(line.at(5.0), [3.0, 2.0])
    assert line.project(np.array([2.0, 1.0]), 0.0, 7.0) == pytest.approx(2.0)
    line.extend([[6.0, 4.0]])
    assert line.length == pytest.approx(10.0)


def test_follows_an_l_shaped_path_and_finishes():
    site = open_site()
    follower = WaypointFollower([[25.0, 5.0], [25.0, 25.0]])
    run = fly(site, follower)
    assert run.termination == "done"
    assert np.linalg.norm(run.path[-1, :2] - [25.0, 25.0]) < 1.0
    on_leg = run.path[(run.path[:, 0] > 8.0) & (run.path[:, 0] < 20.0)]
    assert np.abs(on_leg[:, 1] - 5.0).max() < 0.3  # tracks the first leg closely
    turns = np.abs(np.diff(run.poses[:, 3]))
    turns = np.minimum(turns, 2 * math.pi - turns)
    assert turns.max() <= math.radians(15.0) + 1e-9  # never more than the yaw classes allow


def test_holds_the_survey_altitude():
    site = open_site(altitude=3.0)
    follower = WaypointFollower([[35.0, 5.0]], FollowerConfig(survey_altitude_m=6.0))
    run = fly(site, follower)
    assert run.poses[-1, 2] == pytest.approx(6.0, abs=0.3)
    assert run.metrics["collisions"] == 0


def test_waypoint_behind_does_not_make_it_circle_forever():
    site = open_site(heading=0.0)
    # a waypoint 1 m to the side: inside the turning circle, unreachable directly
    follower = WaypointFollower([[5.5, 6.0], [30.0, 20.0]])
    run = fly(site, follower, max_steps=200)
    assert run.termination == "done" and run.steps < 80


def test_bad_config():
    for kwargs in ({"lookahead_m": 0.0}, {"survey_altitude_m": -1.0}, {"altitude_horizon_m": 0}):
        with pytest.raises(UivnavError):
            FollowerConfig(**kwargs)
    with pytest.raises(UivnavError, match="no waypoints"):
        fly(open_site(), WaypointFollower())
