"""BCD coverage: never collides, never leaves the site, sees ≥ 95% of it, ignores the OOI."""

import numpy as np
import pytest

from uivnav.baselines.bcd import (
    BCDConfig,
    BCDController,
    BCDPlanner,
    decompose,
    free_region,
    lane_positions,
    lane_spacing,
)
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.controller import prior_knowledge
from uivnav.sim.metrics import footprint_half_width
from uivnav.sim.rollout import fly
from uivnav.sim.scenarios import SCENARIOS, Canvas, scenario
from uivnav.sim.vehicle import VehicleConfig, start_pose
from uivnav.sim.world import OBSTACLE, OOI, StartPose


def small_site(obstacles=((14.0, 8.0), (27.0, 16.0)), width=40.0, height=24.0):
    """40 m × 24 m at 0.25 m: 2 m wide OOI stripes across the lanes, round obstacles."""
    c = Canvas(width, height, 0.25)
    c.ooi = np.floor(c.x / 2.0) % 2 == 0
    for ox, oy in obstacles:
        c.obstacle |= c.disc(ox, oy, 1.5)
    c.ooi &= ~c.obstacle
    return c.site("small", "oyster", StartPose(3.0, height / 2, 0.0, 5.0))


@pytest.fixture(scope="module")
def small_run():
    site = small_site()
    controller = BCDController()
    return site, controller, fly(site, controller)


def test_covers_the_small_site_safely(small_run):
    site, controller, run = small_run
    m = run.metrics
    assert run.termination == "done"
    assert m["collisions"] == 0 and m["out_of_site"] == 0
    assert m["site_coverage"] >= 0.95
    assert m["ooi_imaged_share"] >= 0.95
    assert controller.planner.skipped_lanes == 0


def test_ooi_fraction_is_close_to_the_area_share(small_run):
    site, _, run = small_run
    assert run.metrics["ooi_fraction"] == pytest.approx(site.area_share(OOI), abs=0.06)


def test_flown_path_keeps_clear_of_obstacles(small_run):
    site, _, run = small_run
    xs, ys = site.cell_centres()
    rows, cols = np.nonzero(site.classes == OBSTACLE)
    obstacle_xy = np.stack([xs[cols], ys[rows]], axis=1)
    gaps = np.linalg.norm(run.path[::10, None, :2] - obstacle_xy[None], axis=2).min()
    assert gaps > 0.5


def test_lanes_alternate_and_follow_the_longer_side(small_run):
    _, controller, _ = small_run
    planner = controller.planner
    assert planner.along_x  # 40 m wide, 24 m tall: lanes run east-west
    across = sorted({lane.across for cell in planner.cells for lane in cell})
    assert len(across) >= 2
    assert np.diff(across).max() <= planner.spacing + 1e-9


def test_plan_never_uses_the_ooi():
    site = small_site()
    bare = prior_knowledge(site)
    assert not (bare.classes == OOI).any()
    rng = np.random.default_rng
    a = BCDPlanner().plan(prior_knowledge(site), start_pose(site), VehicleConfig(), rng(1))
    flipped = site.classes.copy()
    flipped[site.classes == OOI] = 0
    flipped[(site.classes == 0)] = OOI
    other = prior_knowledge(type(site)(**{**site.__dict__, "classes": flipped}))
    b = BCDPlanner().plan(other, start_pose(site), VehicleConfig(), rng(1))
    np.testing.assert_array_equal(a, b)


def test_obstacle_splits_lanes_into_cells():
    site = small_site(obstacles=((20.0, 12.0),))
    region = free_region(site, 1.5)
    cells = decompose(region, True, 6.0, 2.0)
    lanes = [lane for cell in cells for lane in cell]
    blocked = [lane for lane in lanes if abs(lane.across - 12.0) < 3.0]
    assert blocked and len(cells) >= 3  # below, left/right of the obstacle, above
    for lane in blocked:  # no lane interval runs through the obstacle inflated by 1.5 m
        chord = np.sqrt(3.0**2 - (lane.across - 12.0) ** 2)
        assert lane.hi <= 20.0 - chord + 0.15 or lane.lo >= 20.0 + chord - 0.15


def test_lane_grid_offset_keeps_every_point_within_reach():
    for phase in np.linspace(0.0, 0.99, 12):
        lanes = lane_positions(1.5, 38.5, 10.0, phase, reach=5.6)
        assert len(lanes) in (4, 5) and np.diff(lanes).max() <= 37.0 / 4 + 1e-9
        probe = np.linspace(1.5, 38.5, 400)
        assert np.abs(probe[:, None] - np.array(lanes)[None]).min(axis=1).max() <= 5.6 + 1e-9
    assert lane_positions(1.5, 38.5, 10.0, 0.5, 5.6) == pytest.approx(
        [6.125, 15.375, 24.625, 33.875]
    )


def test_lane_phase_comes_from_the_seed():
    site = small_site(obstacles=())
    one, two, other = BCDController(), BCDController(), BCDController()
    fly(site, one, seed=5, max_steps=1)
    fly(site, two, seed=5, max_steps=1)
    fly(site, other, seed=6, max_steps=1)
    assert one.planner.phase == two.planner.phase != other.planner.phase
    fixed = BCDController(BCDConfig(lane_phase=0.25))
    fly(site, fixed, seed=5, max_steps=1)
    assert fixed.planner.phase == 0.25


def test_lane_spacing_comes_from_the_camera_footprint():
    cam = CameraConfig()
    cfg = BCDConfig(overlap=0.25)
    half = footprint_half_width(cam, 5.0, cfg.usable_range_m)
    assert lane_spacing(cfg, cam, 5.0) == pytest.approx(2 * half * 0.75)
    assert lane_spacing(BCDConfig(lane_spacing_m=3.0), cam, 5.0) == 3.0
    with pytest.raises(UivnavError, match="sees no seabed"):
        lane_spacing(BCDConfig(usable_range_m=4.0), cam, 5.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"overlap": 1.0},
        {"clearance_m": 0.0},
        {"lane_axis": "z"},
        {"lane_spacing_m": -1.0},
        {"lane_phase": 1.0},
    ],
)
def test_bad_config(kwargs):
    with pytest.raises(UivnavError):
        BCDConfig(**kwargs)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_every_scenario_is_covered_safely():
    for name in SCENARIOS:
        site = scenario(name)
        run = fly(site, BCDController())
        m = run.metrics
        assert run.termination == "done", name
        assert m["collisions"] == 0 and m["out_of_site"] == 0, name
        assert m["site_coverage"] >= 0.95, (name, m["site_coverage"])
