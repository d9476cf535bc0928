"""Metrics on hand-built sites where every answer is known exactly."""

import math

import numpy as np
import pytest

from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.metrics import MetricsAccumulator, footprint_half_width, in_view, pitch_metrics
from uivnav.sim.vehicle import Pose, StepResult
from uivnav.sim.world import OBSTACLE, OOI, SiteMap, StartPose


def _result(points, collided=False, out=False, heading=0.0) -> StepResult:
    path = np.array([[x, y, 3.0] for x, y in points], float)
    end = path[-1]
    return StepResult(Pose(end[0], end[1], end[2], heading, 0.0), path, collided, out)


def _flat_site(rows=40, cols=40, res=0.5) -> SiteMap:
    return SiteMap("flat", np.zeros((rows, cols), np.uint8), res, start=StartPose(1.0, 1.0))


def test_straight_line_across_half_ooi_map(half_ooi_site):
    acc = MetricsAccumulator(half_ooi_site)
    # north from y = 2 to y = 8 at x = 1: 3 m of the 6 m lie over the OOI half (y ≥ 5)
    acc.add(_result([(1.0, 2.0), (1.0, 4.0)]))
    acc.add(_result([(1.0, 4.0), (1.0, 6.5), (1.0, 8.0)]))
    m = acc.summary()
    assert m["path_length_m"] == pytest.approx(6.0)
    assert m["ooi_distance_m"] == pytest.approx(3.0)
    assert m["ooi_fraction"] == pytest.approx(0.5)
    assert m["steps"] == 2 and m["collisions"] == 0 and m["out_of_site"] == 0


def test_diagonal_segment_is_split_exactly_at_grid_lines(half_ooi_site):
    acc = MetricsAccumulator(half_ooi_site)
    acc.add(_result([(2.1, 4.1), (6.1, 8.1)]))  # one long segment, crossing many cells
    m = acc.summary()
    assert m["path_length_m"] == pytest.approx(4 * math.sqrt(2))
    assert m["ooi_distance_m"] == pytest.approx(3.1 * math.sqrt(2))
    assert m["ooi_fraction"] == pytest.approx(3.1 / 4.0)


def test_ground_track_ignores_depth_changes(half_ooi_site):
    acc = MetricsAccumulator(half_ooi_site)
    path = np.array([[1.0, 6.0, 3.0], [4.0, 6.0, 7.0]])
    acc.add(StepResult(Pose(4.0, 6.0, 7.0), path, False, False))
    assert acc.summary()["path_length_m"] == pytest.approx(3.0)
    assert acc.summary()["ooi_fraction"] == pytest.approx(1.0)


def test_events_are_counted(half_ooi_site):
    acc = MetricsAccumulator(half_ooi_site)
    acc.add(_result([(1.0, 1.0), (2.0, 1.0)], collided=True))
    acc.add(_result([(2.0, 1.0), (3.0, 1.0)], out=True))
    m = acc.summary()
    assert (m["collisions"], m["out_of_site"], m["steps"]) == (1, 1, 2)
    assert m["ooi_fraction"] is None  # a run that collided has no OOI fraction


def test_empty_run_has_zero_metrics(half_ooi_site):
    m = MetricsAccumulator(half_ooi_site).summary()
    assert m["path_length_m"] == 0.0 and m["ooi_fraction"] == 0.0 and m["site_coverage"] == 0.0


def test_nadir_camera_sees_exactly_its_square_footprint():
    # A camera pointing straight down with 90°×90° FOV from 2 m sees |dx|, |dy| ≤ 2 m.
    site = _flat_site()
    cam = CameraConfig(width=16, height=16, hfov_deg=90.0, vfov_deg=90.0, tilt_down_deg=90.0)
    acc = MetricsAccumulator(site, cam, usable_range_m=10.0)
    acc.look(Pose(10.1, 10.1, 2.0, 0.0, 0.0))
    xs, ys = site.cell_centres()
    expect = (np.abs(ys[:, None] - 10.1) <= 2.0) & (np.abs(xs[None, :] - 10.1) <= 2.0)
    np.testing.assert_array_equal(acc.seen, expect)
    assert acc.summary()["site_coverage"] == pytest.approx(expect.sum() / expect.size)


def test_usable_range_cuts_the_footprint():
    site = _flat_site()
    cam = CameraConfig(width=16, height=16, hfov_deg=90.0, vfov_deg=90.0, tilt_down_deg=90.0)
    acc = MetricsAccumulator(site, cam, usable_range_m=2.5)
    acc.look(Pose(10.1, 10.1, 2.0, 0.0, 0.0))
    xs, ys = site.cell_centres()
    d2 = (ys[:, None] - 10.1) ** 2 + (xs[None, :] - 10.1) ** 2 + 4.0
    np.testing.assert_array_equal(acc.seen, d2 <= 2.5**2)


def test_forward_camera_never_sees_behind():
    site = _flat_site()
    acc = MetricsAccumulator(site)
    acc.look(Pose(10.0, 10.0, 3.0, 0.0, 0.0))  # heading east
    xs, _ = site.cell_centres()
    seen_cols = np.flatnonzero(acc.seen.any(axis=0))
    assert seen_cols.size and xs[seen_cols].min() > 10.0
    # ... but the same pose turned round sees the west side
    acc.look(Pose(10.0, 10.0, 3.0, math.pi, 0.0))
    assert xs[np.flatnonzero(acc.seen.any(axis=0))].min() < 10.0


def test_ooi_and_site_coverage_count_their_own_cells():
    classes = np.zeros((40, 40), np.uint8)
    classes[:, 20:] = OOI  # east half (x ≥ 10 m) is OOI
    classes[0:4, 0:4] = OBSTACLE
    site = SiteMap("halves", classes, 0.5, start=StartPose(5.0, 5.0))
    cam = CameraConfig(width=16, height=16, hfov_deg=90.0, vfov_deg=90.0, tilt_down_deg=90.0)
    acc = MetricsAccumulator(site, cam)
    acc.look(Pose(12.1, 10.1, 2.0))  # sees x in [10.1, 14.1]: only OOI cells
    m = acc.summary()
    n_seen = int(acc.seen.sum())
    assert m["ooi_imaged_share"] == pytest.approx(n_seen / (classes == OOI).sum())
    assert m["site_coverage"] == pytest.approx(n_seen / (classes != OBSTACLE).sum())


def test_footprint_half_width_matches_geometry():
    nadir = CameraConfig(width=16, height=16, hfov_deg=90.0, vfov_deg=90.0, tilt_down_deg=90.0)
    assert footprint_half_width(nadir, 2.0, 100.0) == pytest.approx(2.0, abs=0.06)
    assert footprint_half_width(CameraConfig(), 12.0, 10.0) == 0.0  # range shorter than altitude
    # default camera at 5 m: the range limit, not the FOV, sets the swath
    half = footprint_half_width(CameraConfig(), 5.0, 10.0)
    assert 5.0 < half < math.sqrt(10.0**2 - 5.0**2)


def test_in_view_optical_axis():
    cam = CameraConfig()
    # a point straight along the optical axis (30° down, heading north) is in view
    d = 5.0
    dx, dy, dz = 0.0, d * math.cos(math.radians(30)), -d * math.sin(math.radians(30))
    assert in_view(np.array(dx), np.array(dy), np.array(dz), math.pi / 2, 0.0, cam, 10.0)
    assert not in_view(np.array(dx), np.array(-dy), np.array(dz), math.pi / 2, 0.0, cam, 10.0)


def test_bad_usable_range(half_ooi_site):
    with pytest.raises(UivnavError, match="usable_range_m"):
        MetricsAccumulator(half_ooi_site, usable_range_m=0.0)


def test_ooi_fraction_is_taken_over_the_budget_when_the_flight_is_shorter(half_ooi_site):
    acc = MetricsAccumulator(half_ooi_site, budget_m=12.0)
    acc.add(_result([(1.0, 6.0), (4.0, 6.0)]))  # 3 m, all over OOI
    assert acc.summary()["ooi_fraction"] == pytest.approx(3.0 / 12.0)
    acc.add(_result([(4.0, 6.0), (4.0, 5.5), (4.0, 2.0)]))  # 4 m more, 1 m over OOI (y ≥ 5)
    acc.add(_result([(4.0, 2.0), (10.0, 2.0)]))  # 6 m over sand: 13 m flown > budget
    assert acc.summary()["ooi_fraction"] == pytest.approx(4.0 / 13.0)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_budget_is_refused(half_ooi_site, bad):
    with pytest.raises(UivnavError, match="budget_m must be a positive number"):
        MetricsAccumulator(half_ooi_site, budget_m=bad)


def test_a_wall_hides_the_ooi_behind_it():
    classes = np.zeros((40, 80), np.uint8)
    classes[:, 60:] = OOI  # OOI east of x = 30 m
    site = SiteMap("walled", classes, 0.5, obstacle_height_m=8.0, start=StartPose(5.0, 10.0))
    open_view = MetricsAccumulator(site)
    open_view.look(Pose(24.0, 10.0, 3.0, 0.0, 0.0))  # looking east at the OOI from 6 m
    assert open_view.summary()["ooi_imaged_share"] > 0.02
    walled = classes.copy()
    walled[:, 54:56] = OBSTACLE  # a wall at x = 27–28 m, 8 m tall, between camera and OOI
    hidden = MetricsAccumulator(SiteMap("walled", walled, 0.5, start=StartPose(5.0, 10.0)))
    hidden.look(Pose(24.0, 10.0, 3.0, 0.0, 0.0))
    assert hidden.summary()["ooi_imaged_share"] == 0.0
    assert hidden.seen[:, 40:54].any()  # the sand before the wall is still seen


def test_a_site_without_ooi_has_empty_shares_not_a_division_by_zero():
    acc = MetricsAccumulator(_flat_site())
    acc.add(_result([(5.0, 5.0), (8.0, 5.0)]))
    m = acc.summary()
    assert m["ooi_imaged_share"] is None and m["distance_to_50_m"] is None
    assert m["ooi_fraction"] == 0.0 and m["site_coverage"] > 0.0


def test_curve_never_falls_and_milestones_are_where_it_first_crosses(half_ooi_site):
    acc = MetricsAccumulator(half_ooi_site)
    acc.look(Pose(1.0, 1.0, 3.0, 0.0, 0.0))
    for k in range(1, 40):  # a lawnmower over the 20 m × 10 m site, turning at the ends
        y = 1.0 + 2.0 * (k // 10)
        x = 1.0 + 1.8 * (k % 10) if (k // 10) % 2 == 0 else 17.2 - 1.8 * (k % 10)
        last = acc._curve[-1][0]
        acc.add(_result([(x - 0.1, y), (x, y)], heading=0.0 if (k // 10) % 2 == 0 else math.pi))
        assert acc.path_length_m == pytest.approx(last + 0.1)
    curve = acc.curve
    assert (np.diff(curve[:, 1]) >= 0).all() and curve[-1, 1] == acc.summary()["ooi_imaged_share"]
    m = acc.summary()
    for p in (50, 80, 90):
        d = m[f"distance_to_{p}_m"]
        if d is None:
            assert curve[-1, 1] < p / 100
        else:
            first = curve[np.argmax(curve[:, 1] >= p / 100), 0]
            assert d == pytest.approx(first)
    assert m["distance_to_50_m"] is not None


def test_distance_outside_the_map_is_measured(half_ooi_site):
    acc = MetricsAccumulator(half_ooi_site)
    acc.add(_result([(18.0, 5.0), (23.0, 5.0)], out=True))  # the site is 20 m wide
    m = acc.summary()
    assert m["outside_m"] == pytest.approx(3.0) and m["path_length_m"] == pytest.approx(5.0)
    assert m["ooi_distance_m"] == pytest.approx(2.0)  # beyond the map is sand


def test_pitch_metrics_count_extremes_flips_and_the_largest_pitch():
    actions = np.array([[3, 3], [3, 0], [3, 6], [3, 4], [3, 0]])
    poses = np.zeros((6, 5))
    poses[2, 4], poses[3, 4] = np.radians(15.0), np.radians(-12.0)
    m = pitch_metrics(actions, poses)
    assert m["pitch_extreme_share"] == pytest.approx(3 / 5)
    assert m["pitch_flip_share"] == pytest.approx(2 / 4)  # 0→6 and 4→0; 3→0 is 3 classes
    assert m["pitch_max_deg"] == pytest.approx(15.0)
    empty = pitch_metrics(np.zeros((0, 2)), poses[:1])
    assert empty["pitch_extreme_share"] is None and empty["pitch_flip_share"] is None
