"""The closed-loop loop: stopping rules, what controllers see, frames, determinism."""

import math

import numpy as np
import pytest

from uivnav.actions import HOLD, Action
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.rollout import fly
from uivnav.sim.world import OOI, SiteMap, StartPose


class Scripted:
    """Flies straight (or a fixed action); records what it was given; done after ``limit``."""

    name = "scripted"
    needs_frames = False

    def __init__(self, action: Action = HOLD, limit: int | None = None) -> None:
        self.action, self.limit, self.acts = action, limit, 0
        self.observations = []

    def reset(self, prior, start, vehicle, rng) -> None:
        self.prior, self.start, self.vehicle, self.rng = prior, start, vehicle, rng

    def act(self, obs) -> Action:
        self.acts += 1
        self.observations.append(obs)
        return self.action

    def done(self) -> bool:
        return self.limit is not None and self.acts > self.limit


class Watcher(Scripted):
    name = "watcher"
    needs_frames = True


def test_a_run_that_flies_straight_out_of_the_map_is_scored_over_its_budget(half_ooi_site):
    site = half_ooi_site.with_start(StartPose(2.0, 6.0, 0.0, 5.0))
    run = fly(site, Scripted(), budget_m=100.0)  # east from x = 2 on a 20 m wide site
    assert run.termination == "lost"  # more than 20 m beyond the map
    assert run.metrics["collisions"] == 0 and run.metrics["out_of_site"] > 0
    assert run.poses[-1, 0] > site.width_m + 20.0 and run.poses[-2, 0] <= site.width_m + 20.0
    flown = run.metrics["path_length_m"]
    assert flown == pytest.approx(run.path[-1, 0] - 2.0) and flown < 100.0
    assert run.metrics["outside_m"] == pytest.approx(run.path[-1, 0] - site.width_m)
    assert run.metrics["ooi_fraction"] == pytest.approx(18.0 / 100.0)  # over the budget
    assert run.curve[-1, 0] == 100.0 and run.curve[-1, 1] == run.curve[-2, 1]  # flat to budget
    assert run.actions.shape == (run.steps, 2) and (run.actions == 3).all()


@pytest.mark.parametrize("bad", [0.0, -3.0, float("nan"), float("inf")])
def test_bad_budgets_are_refused(half_ooi_site, bad):
    with pytest.raises(UivnavError, match="budget_m must be a positive number"):
        fly(half_ooi_site, Scripted(), budget_m=bad)


def test_budget_stops_the_run(half_ooi_site):
    run = fly(half_ooi_site, Scripted(), budget_m=4.5)  # obstacle 12 m ahead
    assert run.termination == "budget"
    assert run.steps == 5 and run.metrics["path_length_m"] == pytest.approx(5.0)


def test_collision_stops_the_run(half_ooi_site):
    site = half_ooi_site.with_start(StartPose(10.0, 2.0, 0.0, 5.0))  # obstacle at x 14–16
    run = fly(site, Scripted())
    assert run.termination == "collision" and run.metrics["collisions"] == 1
    assert run.path[-1, 0] == pytest.approx(14.0, abs=0.06)


def test_done_discards_the_last_action_and_max_steps_caps(half_ooi_site):
    run = fly(half_ooi_site, Scripted(limit=3))
    assert run.termination == "done" and run.steps == 3
    circling = half_ooi_site.with_start(StartPose(10.0, 8.0, 0.0, 5.0))
    run = fly(circling, Scripted(Action(0, 3)), max_steps=30)  # circles right forever
    assert run.termination == "max_steps" and run.steps == 30


def test_controller_gets_prior_without_ooi_and_a_seeded_rng(half_ooi_site):
    a, b = Scripted(limit=2), Scripted(limit=2)
    fly(half_ooi_site, a, seed=4)
    fly(half_ooi_site, b, seed=4)
    assert not (a.prior.classes == OOI).any() and (half_ooi_site.classes == OOI).any()
    assert a.rng.integers(1 << 30) == b.rng.integers(1 << 30)
    assert [o.step for o in a.observations] == [0, 1, 2]
    assert a.observations[1].distance_m == pytest.approx(1.0)
    assert a.observations[0].rgb is None


def test_frames_are_rendered_for_controllers_that_need_them():
    classes = np.zeros((20, 40), np.uint8)
    classes[:10] = OOI
    site = SiteMap("tiny", classes, 0.5, start=StartPose(2.0, 5.0, 0.0, 3.0))
    cam = CameraConfig(width=16, height=12)
    watcher = Watcher(limit=2)
    run = fly(site, watcher, camera=cam, record_frames=True)
    assert watcher.observations[0].rgb.shape == (12, 16, 3)
    assert watcher.observations[0].depth.shape == (12, 16)
    assert len(run.frames) == 3  # one per observation, the discarded last one included
    again = fly(site, Watcher(limit=2), camera=cam, record_frames=True)
    np.testing.assert_array_equal(run.frames[1].rgb, again.frames[1].rgb)


def test_same_seed_same_trajectory(half_ooi_site):
    from uivnav.baselines.random_actions import RandomActions

    site = half_ooi_site.with_start(StartPose(10.0, 6.0, 0.0, 5.0))
    one = fly(site, RandomActions(), max_steps=15, seed=3)
    two = fly(site, RandomActions(), max_steps=15, seed=3)
    other = fly(site, RandomActions(), max_steps=15, seed=4)
    np.testing.assert_array_equal(one.poses, two.poses)
    assert one.metrics == two.metrics
    assert not np.array_equal(one.actions[:5], other.actions[:5])


def test_bad_budget(half_ooi_site):
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(UivnavError, match="budget_m"):
            fly(half_ooi_site, Scripted(), budget_m=bad)
