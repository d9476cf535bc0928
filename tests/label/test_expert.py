"""The programmed expert on hand-built frames (a flat seabed ray-cast in the test)."""

import math

import numpy as np
import pytest

from uivnav.actions import CENTER_CLASS, N_CLASSES, Action, ActionTable
from uivnav.errors import UivnavError
from uivnav.label.expert import Expert, ExpertConfig, ExpertController
from uivnav.sim.camera import CameraConfig
from uivnav.sim.controller import Controller, Observation
from uivnav.sim.rollout import fly
from uivnav.sim.scenarios import scenario
from uivnav.sim.vehicle import Pose, VehicleConfig
from uivnav.sim.world import OBSTACLE, OOI, SiteMap, StartPose

CAM = CameraConfig(width=80, height=60)


def frame(altitude=5.0, pitch_deg=0.0, ooi=(), boxes=(), camera=CAM):
    """Depth and seg of a flat seabed seen from ``altitude``.

    ``ooi``: rectangles (f0, f1, l0, l1) on the seabed in forward/left metres from the vehicle;
    ``boxes``: obstacles (f0, f1, l0, l1, height).
    """
    e = math.radians(pitch_deg - camera.tilt_down_deg)
    up = np.array([0.0, -math.cos(e), math.sin(e)])
    fwd = np.array([0.0, math.sin(e), math.cos(e)])
    left = np.cross(up, fwd)
    rays = camera.pixel_rays().astype(np.float64)
    rf, rl, ru = rays @ fwd, rays @ left, rays @ up
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(ru < 0, -altitude / ru, np.inf)
    depth = np.minimum(t_ground, camera.max_range_m)
    seg = np.zeros(depth.shape, np.uint8)
    f, lft = t_ground * rf, t_ground * rl
    for f0, f1, l0, l1 in ooi:
        seg[(f >= f0) & (f <= f1) & (lft >= l0) & (lft <= l1) & (t_ground < camera.max_range_m)] = 1
    for f0, f1, l0, l1, h in boxes:
        with np.errstate(divide="ignore", invalid="ignore"):
            lo, hi = np.full(depth.shape, 0.0), np.full(depth.shape, np.inf)
            for comp, a, b in ((rf, f0, f1), (rl, l0, l1), (ru, -altitude, h - altitude)):
                ta, tb = a / comp, b / comp
                lo = np.maximum(lo, np.fmin(ta, tb))
                hi = np.minimum(hi, np.fmax(ta, tb))
        hit = (lo <= hi) & (lo < depth)
        depth[hit] = lo[hit]
        seg[hit] = 2
    return depth.astype(np.float32), seg


def expert(**kw):
    return Expert(CAM, ExpertConfig(**kw))


def test_ooi_only_on_the_left_turns_left():
    depth, seg = frame(ooi=[(4.0, 12.0, 2.0, 8.0)])
    d = expert().decide(depth, seg, 0.0)
    assert d.action.yaw_class > CENTER_CLASS
    mirrored = frame(ooi=[(4.0, 12.0, -8.0, -2.0)])
    assert expert().label(*mirrored, 0.0).yaw_class < CENTER_CLASS


def test_ooi_dead_ahead_keeps_straight_and_level():
    assert expert().label(*frame(ooi=[(3.0, 15.0, -2.0, 2.0)]), 0.0) == Action(3, 3)


def test_search_mode_sweeps_when_no_ooi_in_view():
    assert expert().label(*frame(), 0.0) == Action(6, 3)  # the default sweeps left, level
    assert expert(search="right").label(*frame(), 0.0).yaw_class == 0
    assert expert(search="straight").label(*frame(), 0.0) == Action(3, 3)


def test_obstacle_dead_ahead_turns_away_and_never_into_it():
    # A tall block just right of the centre line, 4 m ahead: the expert turns left, away from it.
    depth, seg = frame(ooi=[(3.0, 15.0, -1.5, 1.5)], boxes=[(4.0, 6.0, -3.0, 0.8, 8.0)])
    d = expert().decide(depth, seg, 0.0)
    assert d.action.yaw_class > CENTER_CLASS
    assert d.blocked_at_m[CENTER_CLASS] < 5.0
    assert d.blocked_at_m[d.action.yaw_class] >= ExpertConfig().danger_m
    # Mirrored: turns right. OOI on the far side of the obstacle does not pull it in.
    depth, seg = frame(ooi=[(3.0, 15.0, -1.5, 1.5)], boxes=[(4.0, 6.0, -0.8, 3.0, 8.0)])
    assert expert().label(depth, seg, 0.0).yaw_class < CENTER_CLASS


def test_wall_across_the_whole_view_climbs_and_turns_hard():
    depth, seg = frame(boxes=[(3.0, 5.0, -30.0, 30.0, 8.0)])
    d = expert().decide(depth, seg, 0.0)
    assert d.action.yaw_class in (0, 6)
    assert d.action.pitch_class == 0  # every path blocked: nose up at once, past the easing
    assert "blocked" in d.reason


def test_low_obstacle_far_below_is_harmless():
    depth, seg = frame(ooi=[(3.0, 15.0, -2.0, 2.0)], boxes=[(6.0, 7.0, -1.0, 1.0, 0.5)])
    assert expert().label(depth, seg, 0.0).yaw_class == CENTER_CLASS


def test_larger_far_patch_beats_smaller_near_one():
    # The paper's E-shape: a narrow patch close on the right, a wide one further on the left.
    near_small = (3.0, 6.0, -3.5, -1.5)
    far_large = (9.0, 16.0, 1.5, 9.0)
    d = expert().decide(*frame(ooi=[near_small, far_large]), 0.0)
    assert d.action.yaw_class > CENTER_CLASS
    # The near patch alone attracts a right turn: it is the size that decides, not the side.
    assert expert().label(*frame(ooi=[near_small]), 0.0).yaw_class < CENTER_CLASS


def test_pitch_holds_the_survey_altitude():
    low = expert().decide(*frame(altitude=2.5), 0.0)
    high = expert().decide(*frame(altitude=8.0), 0.0)
    assert low.altitude_m == pytest.approx(2.5, abs=0.05)
    assert high.altitude_m == pytest.approx(8.0, abs=0.1)
    assert low.action.pitch_class < CENTER_CLASS < high.action.pitch_class
    # Already climbing at 20° when too low: no further change needed.
    climbing = expert().label(*frame(altitude=2.5, pitch_deg=20.0), math.radians(20.0))
    assert climbing.pitch_class == CENTER_CLASS
    assert expert(target_altitude_m=8.0).label(*frame(altitude=8.0), 0.0).pitch_class == 3


def test_pitch_and_altitude_estimated_from_the_seabed_without_attitude():
    d = expert().decide(*frame(altitude=4.0, pitch_deg=-10.0), None)
    assert d.altitude_m == pytest.approx(4.0, rel=0.03)
    assert math.degrees(d.pitch_rad) == pytest.approx(-10.0, abs=0.5)
    assert d.action.pitch_class == 2  # too low and nose down: ease the nose up, one class
    assert expert(max_pitch_step=3).label(*frame(altitude=4.0, pitch_deg=-10.0)).pitch_class == 0
    d = expert(max_pitch_step=3).decide(*frame(altitude=6.0, pitch_deg=-10.0), None)
    assert d.action.pitch_class == 5  # too high: the target pitch is atan(-1/3) ≈ -18°


def test_pitch_eases_one_class_a_period_unless_every_path_is_blocked():
    """Far below the survey altitude the target is +20°, yet the label is one class up (5°);
    the ±15° classes are only for a climb over an obstacle that blocks every path."""
    low = expert().decide(*frame(altitude=2.0), 0.0)
    assert low.action.pitch_class == CENTER_CLASS - 1
    assert expert(max_pitch_step=2).label(*frame(altitude=2.0), 0.0).pitch_class == 1
    high = expert().label(*frame(altitude=9.0, pitch_deg=10.0), math.radians(10.0))
    assert high.pitch_class == CENTER_CLASS + 1
    for bad in (0, 4, 1.5, True):
        with pytest.raises(UivnavError, match="max_pitch_step"):
            ExpertConfig(max_pitch_step=bad)


def test_frame_of_another_size_uses_the_same_field_of_view():
    big = CameraConfig(width=160, height=120)
    depth, seg = frame(ooi=[(4.0, 12.0, 2.0, 8.0)], camera=big)
    assert expert().label(depth, seg, 0.0).yaw_class > CENTER_CLASS


def test_bad_inputs():
    with pytest.raises(UivnavError, match="shape"):
        expert().label(np.zeros((6, 8), np.float32), np.zeros((6, 9), np.uint8))
    with pytest.raises(UivnavError, match="search"):
        ExpertConfig(search="spiral")
    with pytest.raises(UivnavError, match="danger_m"):
        ExpertConfig(danger_m=0.0)


def test_controller_protocol_and_site_altitude():
    ctrl = ExpertController(camera=CAM)
    assert isinstance(ctrl, Controller)
    assert ctrl.name == "expert" and ctrl.needs_frames and not ctrl.done()
    site = SiteMap("flat", np.zeros((50, 50), np.uint8), 0.5, start=StartPose(5, 5, 0, 3.0))
    vehicle = VehicleConfig(actions=ActionTable(10.0, 10.0))
    ctrl.reset(site, Pose(5, 5, 3), vehicle, np.random.default_rng(0))
    depth, seg = frame(altitude=3.0)
    obs = Observation(Pose(5, 5, 3), 0, 0.0, None, depth, seg)
    assert ctrl.act(obs) == Action(6, 3)  # no OOI: sweeps left; at survey altitude: level
    with pytest.raises(UivnavError, match="needs depth"):
        ctrl.act(Observation(Pose(5, 5, 3), 0, 0.0))


def test_autolabel_labels_every_frame_once_and_resumes(tmp_path, make_dataset, capsys):
    from uivnav.cli import main
    from uivnav.label.expert import AutolabelConfig, autolabel
    from uivnav.label.labels import LABELS_FILE, LabelStore, read_labels

    ds = make_dataset(tmp_path / "ds", n=5, corrupt=[3])
    store = LabelStore(ds / LABELS_FILE)
    store.label("s0_f000", 0, 0, "expert", source="expert")  # as if a run was interrupted
    store.label("s0_f001", 2, 3, "alice")
    out = autolabel(AutolabelConfig(str(ds), batch=2, progress=False))
    assert (out["frames"], out["labelled"], out["already"]) == (5, 3, 1)
    assert len(out["problems"]) == 1 and "s0_f003" in out["problems"][0]
    rows = read_labels(ds / LABELS_FILE).rows
    expert_rows = [r for r in rows if r.annotator == "expert"]
    assert [r.frame_id for r in expert_rows] == ["s0_f000", "s0_f001", "s0_f002", "s0_f004"]
    assert {r.source for r in expert_rows} == {"expert"}
    assert main(["autolabel", str(ds)]) == 0
    assert "labelled 0 frames (4 already had an expert label, 1 problem(s))" in (
        capsys.readouterr().out
    )
    assert len(read_labels(ds / LABELS_FILE).rows) == len(rows)
    assert main(["autolabel", str(tmp_path / "nope")]) == 2


def test_expert_flies_towards_ooi_in_the_simulator_via_the_benchmark_registry():
    from uivnav.evaluate.benchmark import METHODS, MethodContext
    from uivnav.sim.rollout import fly

    classes = np.zeros((60, 80), np.uint8)  # 40 m × 30 m at 0.5 m
    classes[:25, 40:] = 1  # OOI in the north-east, ahead and to the left of the start
    site = SiteMap("tiny", classes, 0.5, start=StartPose(10.0, 15.0, 0.0, 5.0))
    cam = CameraConfig(width=32, height=24)
    ctrl = METHODS["expert"].build(MethodContext(site, cam, VehicleConfig(), 0))
    assert isinstance(ctrl, ExpertController)
    run = fly(site, ctrl, camera=cam, budget_m=20.0, seed=0)
    assert run.metrics["collisions"] == 0 and run.termination == "budget"
    assert run.actions[0, 0] > CENTER_CLASS  # the first turn is to the left
    assert run.metrics["ooi_distance_m"] > 5.0


# --- the confined-water teacher: it slows, stops and turns in place before a wall ---------------

WALL = 10.0  # a wall's height: it reaches the surface


def wall_at(distance, left=(-20.0, 20.0)):
    """A wall across the way ``distance`` m ahead, from ``left[0]`` to ``left[1]`` m left."""
    return (distance, distance + 0.4, left[0], left[1], WALL)


def teacher(**kw):
    return Expert(CAM, ExpertConfig(**kw))


def slanted_wall(near, side):
    """A wall ``near`` m ahead that recedes (45°) to the left (``side`` +1) or the right (-1)."""
    boxes = [(near, near + 0.3, -20.0, 0.0, WALL) if side > 0 else (near, near + 0.3, 0, 20, WALL)]
    for lat in np.arange(0.0, 10.0, 0.25):
        lo, hi = (lat, lat + 0.25) if side > 0 else (-lat - 0.25, -lat)
        boxes.append((near + lat, near + lat + 0.3, lo, hi, WALL))
    return frame(boxes=boxes)


@pytest.mark.parametrize("side", [1, -1])
def test_a_wall_close_ahead_stops_and_turns_in_place_to_the_freer_side(side):
    d = teacher().decide(*slanted_wall(1.2, side), 0.0)
    assert d.action.surge == 0.0 and d.turning == side and "in place" in d.reason
    assert d.action.yaw_class == (N_CLASSES - 1 if side > 0 else 0)  # the hardest turn
    assert d.clear_m[CENTER_CLASS] == pytest.approx(1.2, abs=0.15)


def test_the_turn_goes_on_until_the_way_ahead_is_clear():
    depth, seg = slanted_wall(2.5, 1)  # freer to the left
    # still turning right from the last frame, 2.5 m < resume_m clear ahead: it keeps turning
    d = teacher().decide(depth, seg, 0.0, turning=-1)
    assert d.action == d.action.__class__(0, d.action.pitch_class, 0.0) and d.turning == -1
    clear = frame(boxes=[wall_at(8.0)])
    d = teacher().decide(*clear, 0.0, turning=-1)  # clear ahead: back to the objectives
    assert d.turning is None and d.action.surge == 1.0


def test_surge_follows_the_clearance_and_the_speed():
    depth, seg = frame(boxes=[wall_at(1.6)])
    at_cruise = teacher().decide(depth, seg, 0.0)  # cruise needs 2.0 m, slow 1.25 m
    assert at_cruise.action.surge == 0.5 and at_cruise.turning is None
    at_rest = teacher().decide(depth, seg, 0.0, speed_mps=0.0)  # from rest cruise needs 1.5 m
    assert at_rest.action.surge == 1.0
    far = teacher().decide(*frame(boxes=[wall_at(9.0)]), 0.0)
    assert far.action.surge == 1.0
    cruise_only = teacher(confined=False).decide(depth, seg, 0.0)
    assert cruise_only.action.surge == 1.0 and cruise_only.clear_m is None


@pytest.mark.parametrize(
    "bad",
    [
        {"wall_margin_m": math.nan},
        {"wall_margin_m": -0.1},
        {"resume_m": math.inf},
        {"resume_m": 0.0},
        {"period_s": math.nan},
        {"surge_accel_mps2": 0.0},
        {"wall_corridor_m": -1.0},
        {"look_ahead_m": math.inf},
        {"danger_m": math.nan},
        {"confined": "yes"},
    ],
)
def test_bad_teacher_configs(bad):
    with pytest.raises(UivnavError, match=next(iter(bad))):
        ExpertConfig(**bad)


def tiny_tank(heading_deg=0.0) -> SiteMap:
    """A 12 m × 10 m walled tank, OOI on its floor, the start 4 m from the east wall facing it."""
    classes = np.zeros((50, 60), np.uint8)  # 0.2 m cells
    classes[20:30, 10:40] = OOI
    classes[:2, :] = classes[-2:, :] = classes[:, :2] = classes[:, -2:] = OBSTACLE
    start = StartPose(7.6, 5.0, heading_deg, 3.0)
    return SiteMap("tiny_tank", classes, 0.2, obstacle_height_m=5.0, water_depth_m=5.0,
                   start=start)  # fmt: skip


def test_in_a_tiny_tank_the_teacher_stops_turns_in_place_and_never_hits_the_wall():
    cam = CameraConfig(width=64, height=48)
    site = tiny_tank()
    run = fly(site, ExpertController(camera=cam), camera=cam, max_steps=40, seed=0)
    assert run.metrics["collisions"] == 0 and run.termination == "max_steps"
    stopped = run.surge == 0.0
    assert stopped.any()
    # turning in place, the yaw class flown (= the label) is the hardest turn, one way at a time
    assert set(run.actions[stopped, 0]) <= {0, N_CLASSES - 1}
    # the cruise-only expert flies into that wall
    cruise = ExpertController(camera=cam, config=ExpertConfig(confined=False))
    assert fly(site, cruise, camera=cam, max_steps=40, seed=0).metrics["collisions"] == 1


def test_easing_the_pitch_leaves_the_experts_own_flight_unchanged():
    """The expert never pitched more than one class a period in its own flights, so easing its
    labels changes only the frames it is shown off its path (behaviour cloning, DAgger)."""
    site = scenario("e_shape")
    eased = fly(site, ExpertController(), budget_m=40.0, seed=0)
    full = fly(site, ExpertController(config=ExpertConfig(max_pitch_step=3)), budget_m=40.0, seed=0)
    assert np.array_equal(eased.poses, full.poses) and np.array_equal(eased.actions, full.actions)
    assert set(np.unique(eased.actions[:, 1])) <= {2, 3, 4}
