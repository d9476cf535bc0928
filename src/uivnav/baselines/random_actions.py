"""Uniformly random yaw classes at level pitch: the simplest reference controller.

Each control period it draws a yaw class uniformly from the seven and keeps the pitch class at
"hold", so the vehicle stays level. It uses no frames and no pose: a lower bound for any method.
"""

from __future__ import annotations

import numpy as np

from uivnav.actions import CENTER_CLASS, N_CLASSES, Action
from uivnav.sim.controller import Observation
from uivnav.sim.vehicle import Pose, VehicleConfig
from uivnav.sim.world import SiteMap


class RandomActions:
    """A :class:`~uivnav.sim.controller.Controller` drawing yaw classes from its generator."""

    name = "random"
    needs_frames = False

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)

    def reset(
        self, prior: SiteMap, start: Pose, vehicle: VehicleConfig, rng: np.random.Generator
    ) -> None:
        self._rng = rng

    def act(self, obs: Observation) -> Action:
        return Action(int(self._rng.integers(N_CLASSES)), CENTER_CLASS)

    def done(self) -> bool:
        return False
