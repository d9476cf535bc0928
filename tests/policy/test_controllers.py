"""The shipped policy flown in closed loop: it must not porpoise (issue: ±15° every period)."""

import numpy as np

from uivnav.actions import Action
from uivnav.policy.controllers import NavigatorController
from uivnav.policy.navigator import MODELS_DIR, read_manifest
from uivnav.sim.rollout import fly
from uivnav.sim.scenarios import generate_site


def _porpoises(metrics: dict) -> bool:
    """The survey's pitch limits: ±15° classes in at most 10 % of the periods, jumps of 4 or
    more classes in at most 5 %, the body within ±10°."""
    return (
        metrics["pitch_extreme_share"] > 0.10
        or metrics["pitch_flip_share"] > 0.05
        or metrics["pitch_max_deg"] > 10.0 + 1e-6
    )


class Porpoise:
    """Flies straight, pitching 15° up then 15° down, period after period."""

    needs_frames = False
    name = "porpoise"

    def reset(self, prior, start, vehicle, rng):
        self.k = 0

    def act(self, obs):
        self.k += 1
        return Action(3, 0 if self.k % 2 else 6)

    def done(self):
        return False


def test_a_porpoising_controller_fails_the_pitch_check():
    site = generate_site(np.random.default_rng(7), size_m=(20.0, 16.0))
    run = fly(site, Porpoise(), budget_m=12.0, seed=0)
    assert run.metrics["pitch_extreme_share"] == 1.0 and run.metrics["pitch_flip_share"] == 1.0
    assert _porpoises(run.metrics)


def test_the_shipped_policy_flies_its_pitch_like_its_teacher():
    """Ground-truth IR into the shipped policy on two tiny generated sites (never a benchmark
    scenario): held within the survey's pitch limits, decided by the policy's own rule."""
    root, manifest = read_manifest(MODELS_DIR)
    controller = NavigatorController.ground_truth_ir(root / manifest["policy"])
    for k in (1, 2):
        site = generate_site(np.random.default_rng(90 + k), size_m=(24.0, 18.0))
        run = fly(site, controller, budget_m=30.0, seed=k)
        assert run.steps >= 20, run.termination
        assert not _porpoises(run.metrics), run.metrics
