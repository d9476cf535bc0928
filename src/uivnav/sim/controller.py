"""The one small protocol every method flies through: BCD, random walk, expert, Navigator.

The benchmark runner, DAgger and the deploy loop call ``reset`` once and ``act`` every control
period, whatever the method. A controller that needs camera frames says so with
``needs_frames``; the runner then renders them into the observation.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol, runtime_checkable

import numpy as np

from uivnav.actions import Action
from uivnav.sensors import Attitude
from uivnav.sim.vehicle import Pose, VehicleConfig
from uivnav.sim.world import SiteMap


@dataclass(frozen=True)
class Observation:
    """What a controller may see at one control step.

    ``pose`` is ground truth: only localization-based baselines (BCD, random walk) may use it.
    ``rgb``/``depth``/``seg`` are the camera frame (None when the controller needs no frames).
    ``attitude`` is what the autopilot reports (heading and pitch): all a method without
    localization may know of its pose. ``sonar_m`` is the forward sonar's reading
    (:mod:`uivnav.sim.sonar`: metres, ``inf`` no target, None no sonar or no valid reading).
    """

    pose: Pose
    step: int
    distance_m: float
    rgb: np.ndarray | None = None
    depth: np.ndarray | None = None
    seg: np.ndarray | None = None
    attitude: Attitude | None = None
    sonar_m: float | None = None


@runtime_checkable
class Controller(Protocol):
    """A navigation method. ``done()`` is True when it has nothing left to fly (BCD's plan)."""

    name: str
    needs_frames: bool

    def reset(
        self, prior: SiteMap, start: Pose, vehicle: VehicleConfig, rng: np.random.Generator
    ) -> None:
        """Start a run. ``prior`` is what the site's operator knows: boundary and obstacles only
        (OOI cells are shown as sand, see :func:`prior_knowledge`)."""

    def act(self, obs: Observation) -> Action:
        """The command for this control period."""

    def done(self) -> bool:
        """Whether the controller has finished (then the run ends)."""


def prior_knowledge(site: SiteMap) -> SiteMap:
    """The site as a planner may know it: boundary and obstacles, OOI cells shown as sand."""
    classes = site.classes.copy()
    classes[classes == 1] = 0
    return replace(site, classes=classes)
