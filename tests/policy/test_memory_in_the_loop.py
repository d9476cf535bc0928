"""The survey memory inside the flown method: it never reads the true pose."""

import dataclasses

import numpy as np
import pytest

from uivnav.evaluate.benchmark import METHODS, MethodContext
from uivnav.policy.controllers import check_shipped_models
from uivnav.sim.camera import CameraConfig
from uivnav.sim.rollout import fly
from uivnav.sim.scenarios import Canvas
from uivnav.sim.vehicle import Pose, VehicleConfig
from uivnav.sim.world import StartPose

pytestmark = pytest.mark.skipif(check_shipped_models() is not None, reason="no shipped models")


class PoisonedPose:
    """Hands the wrapped controller a garbage true pose (the attitude stays what it is)."""

    def __init__(self, inner, rng: np.random.Generator) -> None:
        self.inner, self.rng = inner, rng
        self.name, self.needs_frames = inner.name, inner.needs_frames

    def reset(self, prior, start, vehicle, rng) -> None:
        self.inner.reset(prior, start, vehicle, rng)

    def act(self, obs):
        garbage = Pose(*self.rng.uniform(-1e3, 1e3, 5))
        return self.inner.act(dataclasses.replace(obs, pose=garbage))

    def done(self) -> bool:
        return self.inner.done()


def _site():
    c = Canvas(24.0, 16.0, 0.25)
    c.ooi = c.ellipse(14.0, 8.0, 6.0, 3.0)
    return c.site("poison", "oyster", StartPose(3.0, 8.0, 0.0, 4.0))


def test_a_controller_handed_a_poisoned_true_pose_acts_the_same():
    site, camera, vehicle = _site(), CameraConfig(), VehicleConfig()
    ctx = MethodContext(site, camera, vehicle, 0)
    clean = fly(site, METHODS["uivnav"].build(ctx), budget_m=14.0, seed=3)
    poisoned_controller = PoisonedPose(METHODS["uivnav"].build(ctx), np.random.default_rng(9))
    poisoned = fly(site, poisoned_controller, budget_m=14.0, seed=3)
    np.testing.assert_array_equal(clean.actions, poisoned.actions)
    assert clean.steps >= 12
    assert poisoned_controller.inner.navigator.memory.imaged_cells > 0  # the memory was in use


def test_uivnav_area_keeps_to_the_sites_boundary_as_its_survey_box():
    site = _site()  # 24 × 16 m, the start 3 m from the west edge, 8 m from the south
    controller = METHODS["uivnav-area"].build(
        MethodContext(site, CameraConfig(), VehicleConfig(), 0)
    )
    run = fly(site, controller, budget_m=6.0, seed=1)
    memory = controller.navigator.memory
    assert memory.config.survey_box_m == (-3.0, -8.0, 21.0, 8.0)
    assert memory.grid()[memory.area].size == (24 * 2) * (16 * 2)  # 0.5 m cells
    assert run.steps >= 4 and memory.imaged_cells > 0


def test_deploys_navigator_takes_the_survey_box():
    from uivnav.deploy.loop import LoopConfig, make_navigator

    box = (-5.0, -5.0, 40.0, 30.0)
    assert make_navigator("default", LoopConfig(survey_box_m=box)).memory.config.survey_box_m == box
    assert make_navigator("default", LoopConfig()).memory.config.survey_box_m is None


def test_deploys_navigator_takes_the_safety_layers_depth_factor():
    from uivnav.deploy.loop import LoopConfig, make_navigator
    from uivnav.policy.shield import ShieldConfig

    assert make_navigator("default").shield.config.depth_factor == ShieldConfig().depth_factor
    shield = make_navigator("default", LoopConfig(depth_factor=1.6)).shield
    assert shield.config.depth_factor == 1.6


@pytest.mark.parametrize("rate_hz", [0.5, 1.0, 2.5])
def test_deploys_shield_and_memory_step_as_the_vehicle_does_at_any_rate(rate_hz):
    from uivnav.deploy.loop import LoopConfig, make_navigator

    nav = make_navigator("default", LoopConfig(rate_hz=rate_hz))
    period = 1.0 / rate_hz
    assert nav.shield.vehicle.period_s == pytest.approx(period)
    assert nav.memory.config.period_s == pytest.approx(period)
    step = nav.shield.vehicle.speed_mps * nav.shield.vehicle.period_s
    assert step == pytest.approx(nav.memory.config.step_m)  # one dead-reckoned step a tick
