"""The survey memory: dead reckoning from commands and attitude, the seen IR, no true pose."""

import logging
import math

import numpy as np
import pytest

from uivnav.actions import HOLD, Action, ActionTable
from uivnav.errors import UivnavError
from uivnav.perception.ir import segdepth
from uivnav.perception.memory import DeadReckoning, MemoryConfig, SurveyMemory
from uivnav.sensors import Attitude
from uivnav.sim.camera import CameraConfig, camera_to_world
from uivnav.sim.vehicle import Pose, VehicleConfig, step
from uivnav.sim.world import SiteMap

CAMERA = CameraConfig(width=40, height=30)
AT_ONCE = MemoryConfig(search_patience=0)  # the search takes the helm at the first frame


def flat_depth(altitude: float, pitch: float = 0.0, camera: CameraConfig = CAMERA) -> np.ndarray:
    """z-depth of a flat seabed ``altitude`` below a camera at ``pitch``, max range elsewhere."""
    rays = camera.pixel_rays()
    down = -(rays @ camera_to_world(0.0, pitch, camera.tilt_down_deg)[2])
    with np.errstate(divide="ignore"):
        depth = np.where(down > 1e-6, altitude / down, camera.max_range_m)
    return np.minimum(depth, camera.max_range_m).astype(np.float32)


def test_dead_reckoning_along_a_commanded_path_returns_that_path():
    table = ActionTable()
    dr = DeadReckoning(MemoryConfig(step_m=1.0, period_s=2.0), table)
    dr.update(None)  # the first frame: no motion yet
    x = y = heading = 0.0
    for yaw_class in (3, 3, 1, 1, 0, 3, 6, 5, 3):
        action = Action(yaw_class, 3)
        dr.command(action)
        dr.update(None)  # the next frame, with no attitude: the commanded heading
        heading += table.yaw_change_rad(yaw_class)
        x, y = x + math.cos(heading), y + math.sin(heading)
        assert (dr.x, dr.y) == pytest.approx((x, y))
        assert dr.heading == pytest.approx(heading % (2 * math.pi))


def test_dead_reckoning_of_stops_and_turns_in_place_follows_the_vehicle_model():
    site = SiteMap("sand", np.zeros((120, 120), np.uint8), 0.5, water_depth_m=20.0)
    vehicle = VehicleConfig()
    pose = Pose(30.0, 30.0, 5.0, 0.0, 0.0)
    dr = DeadReckoning(MemoryConfig.for_vehicle(vehicle), vehicle.actions)
    dr.update(None)
    start = np.array([pose.x, pose.y])
    plan = [(3, 1.0), (3, 0.0), (0, 0.0), (0, 0.0), (3, 0.5), (6, 1.0), (3, 1.0), (3, 0.0)]
    for yaw_class, surge in plan:
        action = Action(yaw_class, 3, surge=surge)
        pose = step(site, pose, action, vehicle).pose
        dr.command(action)
        dr.update(None)
        assert (dr.x, dr.y) == pytest.approx(tuple(np.array([pose.x, pose.y]) - start), abs=1e-9)
        assert dr.heading == pytest.approx(pose.heading)


def test_reported_attitude_overrides_the_commanded_heading_and_pitch():
    dr = DeadReckoning(MemoryConfig(step_m=2.0, period_s=4.0), ActionTable())
    dr.update(Attitude(math.pi / 2, 0.0))
    dr.command(Action(0, 3))  # commanded 15° right, but the compass says north
    dr.update(Attitude(math.pi / 2, math.radians(60.0)))  # nose up 60°: half the run is climb
    assert (dr.x, dr.y) == pytest.approx((0.0, 1.0), abs=1e-9)


def test_the_seen_ir_marks_a_patch_on_the_second_pass_over_it():
    memory = SurveyMemory(MemoryConfig(recent_periods=10), CAMERA)
    depth = flat_depth(3.0)  # the view spans about 1.6–9.5 m ahead: 8 periods
    seg = np.ones(depth.shape, np.uint8)  # all OOI
    heading = 0.0
    seen_first_pass = []
    for _ in range(12):  # east for 12 m: nothing ahead is seen on the way out
        seen_first_pass.append(memory.observe(depth, seg, Attitude(heading)).sum())
        memory.command(HOLD)
    assert max(seen_first_pass) == 0
    memory.command(Action(3, 3))
    memory.observe(depth, seg, Attitude(math.pi))  # turned round: looking back west
    memory.command(HOLD)
    seen = memory.observe(depth, seg, Attitude(math.pi))
    assert seen.mean() > 0.5  # the patch flown over is drawn apart now
    ir = segdepth(depth, seg, 20.0, seen=seen)
    fresh = segdepth(depth, seg, 20.0)
    grey = (ir[..., 0] == ir[..., 1]) & (ir[..., 1] == ir[..., 2])
    np.testing.assert_array_equal(grey, seen)  # seen OOI is background grey, new OOI colour
    np.testing.assert_array_equal(ir[~seen], fresh[~seen])


def test_after_resurvey_after_frames_with_nothing_new_the_ir_shows_imaged_ooi_again():
    stop = Action(3, 3, surge=0.0)  # hovering over one patch: nothing new after the first look
    depth, seg = flat_depth(3.0), np.ones((30, 40), np.uint8)
    seen, nothing_new = {}, {}
    for after in (0, 3):
        memory = SurveyMemory(MemoryConfig(recent_periods=5, resurvey_after=after), CAMERA)
        seen[after], nothing_new[after] = [], []
        for _ in range(16):
            seen[after].append(memory.observe(depth, seg, Attitude(0.0)).mean())
            nothing_new[after].append(memory.nothing_new)
            memory.command(stop)
    assert nothing_new[0] == nothing_new[3]  # the search still knows nothing new is in view
    assert seen[0][-1] > 0.5  # without a second pass the seabed in range stays greyed
    for plain, second, count in zip(seen[0], seen[3], nothing_new[3], strict=True):
        assert second == (plain if count <= 3 else 0.0)  # then drawn as OOI again
    assert max(nothing_new[3]) > 3


def test_reset_forgets_everything():
    memory = SurveyMemory(MemoryConfig(recent_periods=1), CAMERA)
    depth, seg = flat_depth(3.0), np.ones((30, 40), np.uint8)
    memory.observe(depth, seg, Attitude(0.0))
    assert memory.imaged_cells > 0
    memory.reset()
    assert memory.imaged_cells == 0 and (memory.dr.x, memory.dr.y) == (0.0, 0.0)
    assert memory.observe(depth, seg, Attitude(0.0)).sum() == 0


def test_no_attitude_warns_once_and_falls_back_to_the_commanded_heading(caplog):
    memory = SurveyMemory(camera=CAMERA)
    depth, seg = flat_depth(3.0), np.zeros((30, 40), np.uint8)
    with caplog.at_level(logging.WARNING):
        for _ in range(3):
            memory.observe(depth, seg, None)
            memory.command(Action(2, 3))
        memory.observe(depth, seg, Attitude(float("nan")))  # a garbled reading counts as none
    assert memory.attitude_missing == 4
    assert sum("no ATTITUDE" in r.message for r in caplog.records) == 1
    assert memory.dr.heading == pytest.approx((-3 * math.radians(5.0)) % (2 * math.pi))


@pytest.mark.parametrize(
    "bad",
    [
        {"cell_m": 0.0},
        {"step_m": float("nan")},
        {"recent_periods": 0},
        {"search_patience": -1},
        {"search_patience": True},
        {"resurvey_after": -1},
        {"home_weight": float("nan")},
        {"turn_cost_m_per_rad": -1.0},
        {"extent_m": 1e9},
        {"survey_box_m": (5.0, -5.0, -5.0, 5.0)},  # west of east
        {"survey_box_m": (-5.0, -5.0, 5.0, float("nan"))},
        {"survey_box_m": (-5.0, -5.0, 500.0, 5.0)},  # beyond the grid
    ],
)
def test_bad_memory_settings_are_refused(bad):
    with pytest.raises(UivnavError, match="memory"):
        MemoryConfig(**bad)


def test_a_seen_mask_of_another_shape_is_refused():
    with pytest.raises(UivnavError, match="seen mask shape"):
        segdepth(np.ones((4, 4)), np.ones((4, 4), np.uint8), seen=np.ones((2, 2), bool))


def test_with_nothing_new_in_view_the_search_turns_toward_the_reefs_frontier():
    memory = SurveyMemory(AT_ONCE, camera=CAMERA)
    depth = flat_depth(3.0)
    reef, sand = np.ones(depth.shape, np.uint8), np.zeros(depth.shape, np.uint8)
    memory.observe(depth, reef, Attitude(math.pi / 2))  # a reef imaged to the north
    assert memory.search(HOLD) == HOLD  # the policy decides while new OOI is in view
    memory.command(HOLD)
    memory.observe(depth, sand, Attitude(0.0))  # now facing east: sand only
    turn = memory.search(Action(3, 2))
    assert turn.yaw_class == 6 and turn.pitch_class == 2  # hardest left, the policy's pitch
    assert memory.searching == 1


def test_the_search_waits_its_patience_before_taking_the_helm():
    memory = SurveyMemory(MemoryConfig(search_patience=2), camera=CAMERA)
    depth = flat_depth(3.0)
    reef, sand = np.ones(depth.shape, np.uint8), np.zeros(depth.shape, np.uint8)
    memory.observe(depth, reef, Attitude(math.pi / 2))  # a reef imaged to the north
    helm = []
    for _ in range(4):  # facing east over sand: nothing new in view
        memory.command(HOLD)
        memory.observe(depth, sand, Attitude(0.0))
        helm.append(memory.search(Action(3, 2)).yaw_class)
    assert helm == [3, 3, 6, 6]  # the policy's for two frames, then the turn to the frontier
    memory.command(HOLD)
    memory.observe(depth, reef, Attitude(-math.pi / 2))  # new OOI to the south: patience anew
    memory.command(HOLD)
    memory.observe(depth, sand, Attitude(0.0))
    assert memory.nothing_new == 1 and memory.search(Action(3, 2)) == Action(3, 2)


def test_without_a_frontier_the_policy_keeps_the_helm():
    memory = SurveyMemory(camera=CAMERA)
    nothing = np.full((30, 40), 20.0, np.float32)  # no return within the usable range
    memory.observe(nothing, np.zeros((30, 40), np.uint8), Attitude(0.0))
    assert memory.imaged_cells == 0
    assert memory.search(Action(1, 3)) == Action(1, 3) and memory.searching == 0


def test_with_no_reef_in_sight_the_search_flies_an_expanding_spiral_about_the_start():
    spacing = 8.0
    memory = SurveyMemory(MemoryConfig(spiral_spacing_m=spacing, search_patience=0), camera=CAMERA)
    sand, depth = np.zeros((30, 40), np.uint8), flat_depth(3.0)
    radius, bearing = [], []
    for _ in range(300):  # dead-reckoned on the commanded heading: the memory flies itself
        memory.observe(depth, sand)
        action = memory.search(HOLD)
        memory.command(action)
        radius.append(math.hypot(memory.dr.x, memory.dr.y))
        bearing.append(math.atan2(memory.dr.y, memory.dr.x))
    assert memory.searching >= 290
    turns = np.unwrap(bearing[5:])
    laps = abs(turns[-1] - turns[0]) / (2 * math.pi)
    assert laps > 2.5  # it winds about the start, never off in one direction
    per_lap = (radius[-1] - radius[60]) / (abs(turns[-1] - turns[55]) / (2 * math.pi))
    assert 0.6 * spacing < per_lap < 1.5 * spacing  # rings about a swath apart


def test_the_search_never_heads_at_a_remembered_obstacle():
    memory = SurveyMemory(AT_ONCE, camera=CAMERA)
    depth = flat_depth(3.0)
    reef, sand = np.ones(depth.shape, np.uint8), np.zeros(depth.shape, np.uint8)
    memory.observe(depth, reef, Attitude(math.pi / 2))  # a reef imaged to the north
    memory.command(HOLD)
    memory.observe(depth, sand, Attitude(0.0))
    assert memory.search(HOLD).yaw_class == 6  # hardest left, toward the reef
    memory._obst[:] = True  # an obstacle remembered all around: no heading is clear
    assert memory.search(Action(2, 3)) == Action(2, 3)  # the policy keeps the helm
    memory._obst[:] = False
    memory._obst[memory._obst.shape[0] // 2 + 4, memory._obst.shape[1] // 2] = True  # 2 m north
    assert memory.search(HOLD).yaw_class < 6  # the hardest left would pass it: a gentler one


def test_a_search_that_stalls_beside_an_obstacle_takes_the_helm_back():
    memory = SurveyMemory(MemoryConfig(stall_periods=3, search_patience=0), camera=CAMERA)
    depth, sand = flat_depth(3.0), np.zeros((30, 40), np.uint8)
    memory.observe(depth, np.ones_like(sand), Attitude(math.pi / 2))  # a reef to the north
    wall = depth.copy()
    wall[:12, 26:30] = 6.0  # a pillar ahead (east), a little to the right
    stop = Action(3, 3, surge=0.0)
    decisions = []
    for _ in range(8):  # stopped, facing the pillar: nothing new is imaged after the coast
        memory.command(stop)
        memory.observe(wall, sand, Attitude(0.0))
        assert memory.obstacle_near
        decisions.append(memory.search(stop) == stop)
    assert decisions[0] and not decisions[-1]  # the policy's helm, then the search's
    assert decisions.index(False) >= 3


def test_a_stalled_search_forgives_obstacles_remembered_where_it_has_flown():
    memory = SurveyMemory(MemoryConfig(stall_periods=3, search_patience=0), camera=CAMERA)
    depth, sand = flat_depth(3.0), np.zeros((30, 40), np.uint8)
    memory.observe(depth, np.ones_like(sand), Attitude(math.pi / 2))  # a reef to the north
    for _ in range(4):  # fly east 4 m
        memory.command(HOLD)
        memory.observe(depth, sand, Attitude(0.0))
    n = memory._obst.shape[0] // 2
    memory._obst[n - 3 : n + 4, n + 4 : n + 13] = True  # spurious returns all about the vehicle
    memory._obst[n + 12, n + 17] = True  # and one real obstacle 6 m north, 4 m ahead
    stop = Action(3, 3, surge=0.0)
    memory.command(stop)
    memory.observe(depth, sand, Attitude(0.0))
    assert memory.search(stop) == stop  # boxed in: the policy keeps the helm
    for _ in range(4):  # nothing new imaged while stopped: stalled
        memory.command(stop)
        memory.observe(depth, sand, Attitude(0.0))
    assert memory.search(stop).yaw_class != 3
    obst = memory._obst & ~memory._flown
    assert obst[n + 12, n + 17] and not obst[n - 3 : n + 4, n + 4 : n + 13].any()


def test_what_stands_out_of_the_seabed_is_an_obstacle_even_unsegmented():
    memory = SurveyMemory(camera=CAMERA)
    depth, sand = flat_depth(3.0), np.zeros((30, 40), np.uint8)
    memory.observe(depth, sand, Attitude(0.0))
    assert not memory.obstacle_near and not memory._obst.any()  # flat seabed: nothing stands
    wall = depth.copy()
    wall[:15, 15:25] = 4.0  # a pillar 4 m ahead in the upper middle of the view
    memory.observe(wall, sand, Attitude(0.0))
    assert memory.obstacle_near and memory._obst.any()


def fly_itself(memory: SurveyMemory, depth, seg, periods: int) -> list[tuple[float, float]]:
    """The memory steering a vehicle that turns as commanded, its compass reported as ATTITUDE."""
    heading, track = 0.0, []
    for _ in range(periods):
        memory.observe(depth, seg, Attitude(heading))
        action = memory.search(HOLD)
        memory.command(action)
        heading += memory.dr.actions.yaw_change_rad(action.yaw_class)
        track.append((memory.dr.x, memory.dr.y))
    return track


def test_a_survey_box_keeps_the_search_inside_and_images_all_of_it():
    box = (-6.0, -10.0, 24.0, 10.0)  # 30 × 20 m, the launch point near its west edge
    memory = SurveyMemory(MemoryConfig(survey_box_m=box), camera=CAMERA)
    depth = flat_depth(3.0)
    track = np.array(fly_itself(memory, depth, np.zeros(depth.shape, np.uint8), 250))
    x, y = track[:, 0], track[:, 1]
    # inside but for the turns (also after the whole area is imaged, when it flies straight on
    # until the search turns it back)
    turning = 8.0  # a U-turn at 45° a period drifts about 3 m on
    assert x.min() > box[0] - turning and x.max() < box[2] + turning
    assert y.min() > box[1] - turning and y.max() < box[3] + turning
    assert memory.grid()[memory.area].all()  # every cell of the area imaged
    spiral = SurveyMemory(camera=CAMERA)  # without the box the same search spirals beyond it
    far = np.array(fly_itself(spiral, depth, np.zeros(depth.shape, np.uint8), 250))
    assert np.abs(far[:, 1]).max() > box[3] + turning


def test_without_attitude_the_survey_box_is_dropped():
    memory = SurveyMemory(MemoryConfig(survey_box_m=(-10.0, -10.0, 10.0, 10.0)), camera=CAMERA)
    memory.observe(flat_depth(3.0), np.zeros((30, 40), np.uint8), Attitude(0.0))
    assert memory.area is not None
    memory.command(HOLD)
    memory.observe(flat_depth(3.0), np.zeros((30, 40), np.uint8))  # no ATTITUDE this period
    assert memory.area is None  # the frame is no longer a compass one
    memory.reset()
    assert memory.area is not None


def test_a_survey_box_search_never_orbits_seabed_it_cannot_image():
    """Launched near the box's south edge over sand, the search once orbited a never-imaged
    patch beside the vehicle (a target that near stays out of a forward camera's view); it must
    sweep the box instead."""
    camera = CameraConfig()  # the full-size camera: its footprint starts metres ahead
    memory = SurveyMemory(MemoryConfig(survey_box_m=(-13.0, -3.0, 47.0, 37.0)), camera=camera)
    depth = flat_depth(4.0, camera=camera)
    track = np.array(fly_itself(memory, depth, np.zeros(depth.shape, np.uint8), 200))
    squares = {(int(x // 4), int(y // 4)) for x, y in track}  # 4 m squares visited
    assert len(squares) >= 40  # an orbit visits about 8
    assert memory.grid()[memory.area].mean() > 0.5
