"""Waypoint follower: the controller base the localization-based baselines (BCD, BB) fly with.

It tracks a polyline by pure pursuit: each control period it aims at the point
``lookahead_m`` further along the path than the vehicle's projection onto it and commands the
yaw class nearest to that heading change. The action classes cap the change at ±3δ a period,
the same limit every method has, so the follower turns no tighter than :func:`turn_radius_m`.
Altitude is held at the survey altitude with the pitch classes. Both use the ground-truth pose
(these baselines assume localization; the learned policy gets none). The altitude is measured
against the prior map's seabed, which shows OOI as sand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uivnav.actions import HOLD, Action
from uivnav.errors import UivnavError
from uivnav.sim.controller import Observation
from uivnav.sim.vehicle import Pose, VehicleConfig
from uivnav.sim.world import SiteMap


def turn_radius_m(vehicle: VehicleConfig) -> float:
    """Radius of the tightest circle the vehicle flies: one step per chord at the largest
    heading change (3δ): 0.5·step / sin(1.5δ), ≈ 3.8 m for 1 m steps and δ = 5°."""
    max_turn = 3 * math.radians(vehicle.actions.yaw_delta_deg)
    return 0.5 * vehicle.step_length_m / math.sin(0.5 * max_turn)


def wrap_angle(a):
    """Angle(s) wrapped into (-π, π]."""
    return -((-np.asarray(a) + math.pi) % (2 * math.pi) - math.pi)


@dataclass(frozen=True)
class FollowerConfig:
    """Pure pursuit and altitude hold settings."""

    lookahead_m: float = 1.5
    survey_altitude_m: float | None = None  # None: the site's start altitude
    altitude_horizon_m: float = 3.0  # an altitude error is corrected over this ground distance
    max_survey_pitch_deg: float = 20.0

    def __post_init__(self) -> None:
        if not 0.1 <= self.lookahead_m <= 20:
            raise UivnavError(f"lookahead_m must be in [0.1, 20], got {self.lookahead_m}")
        if self.survey_altitude_m is not None and self.survey_altitude_m <= 0:
            raise UivnavError(f"survey_altitude_m must be positive, got {self.survey_altitude_m}")
        if self.altitude_horizon_m <= 0:
            raise UivnavError(f"altitude_horizon_m must be positive, got {self.altitude_horizon_m}")
        if not 0 <= self.max_survey_pitch_deg <= 80:
            raise UivnavError(
                f"max_survey_pitch_deg must be in [0, 80], got {self.max_survey_pitch_deg}"
            )


class Polyline:
    """A growing 2-D polyline with arc-length lookup."""

    def __init__(self, points: np.ndarray) -> None:
        self.points = np.zeros((0, 2))
        self.s = np.zeros(0)
        self.extend(points)

    def extend(self, points) -> None:
        """Append points (consecutive duplicates are dropped)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        first = not len(self.points)
        chain = pts if first else np.vstack([self.points[-1:], pts])
        if not len(chain):
            return
        ds = np.linalg.norm(np.diff(chain, axis=0), axis=1)
        keep = ds > 1e-9
        new, ds = chain[1:][keep], ds[keep]
        start = 0.0 if first else self.s[-1]
        if first:
            new, ds = np.vstack([chain[:1], new]), np.r_[0.0, ds]
        self.points = np.vstack([self.points, new])
        self.s = np.concatenate([self.s, start + np.cumsum(ds)])

    @property
    def length(self) -> float:
        return float(self.s[-1]) if len(self.s) else 0.0

    def at(self, s: float) -> np.ndarray:
        """Point at arc length ``s`` (clamped to the ends)."""
        if len(self.points) == 1:
            return self.points[0].copy()
        s = min(max(s, 0.0), self.length)
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2))
        span = self.s[i + 1] - self.s[i]
        t = (s - self.s[i]) / span if span > 0 else 0.0
        return self.points[i] + t * (self.points[i + 1] - self.points[i])

    def project(self, p: np.ndarray, s_from: float, s_to: float) -> float:
        """Arc length of the point nearest ``p`` among the segments overlapping [s_from, s_to]."""
        if len(self.points) < 2:
            return 0.0
        i0 = int(np.clip(np.searchsorted(self.s, s_from, side="right") - 1, 0, len(self.s) - 2))
        i1 = int(np.clip(np.searchsorted(self.s, s_to, side="right"), i0 + 1, len(self.s) - 1))
        a, b = self.points[i0:i1], self.points[i0 + 1 : i1 + 1]
        d = b - a
        dd = np.maximum((d * d).sum(axis=1), 1e-12)
        t = np.clip(((p - a) * d).sum(axis=1) / dd, 0.0, 1.0)
        q = a + t[:, None] * d
        j = int(np.argmin(((q - p) ** 2).sum(axis=1)))
        return float(self.s[i0 + j] + t[j] * math.sqrt(dd[j]))


STALL_STEPS = 6  # control periods without progress along the path before skipping ahead
MORE_TRIES = 50  # calls of more() per control period that may return no waypoints


class WaypointFollower:
    """A controller flying a polyline of waypoints by pure pursuit at the survey altitude.

    Subclasses plan the polyline in :meth:`plan` (called by ``reset``) and may grow it in
    :meth:`more` when the vehicle nears its end. ``done()`` turns True at the end of the path.
    """

    name = "follower"
    needs_frames = False

    def __init__(self, waypoints=None, config: FollowerConfig | None = None) -> None:
        self.config = config or FollowerConfig()
        self._waypoints = None if waypoints is None else np.asarray(waypoints, float).reshape(-1, 2)
        self.path = Polyline(np.zeros((0, 2)))
        self._s = 0.0
        self._stalled = 0
        self._done = False

    # --- to override -----------------------------------------------------------------------
    def plan(self, prior: SiteMap, start: Pose, rng: np.random.Generator) -> np.ndarray:
        """The waypoints to fly from ``start`` (default: those given to the constructor)."""
        if self._waypoints is None:
            raise UivnavError(f"{self.name}: no waypoints to follow")
        return self._waypoints

    def more(self, rng: np.random.Generator) -> np.ndarray | None:
        """Further waypoints once the path runs out (None: the run is done)."""
        return None

    # --- Controller protocol ---------------------------------------------------------------
    def reset(
        self, prior: SiteMap, start: Pose, vehicle: VehicleConfig, rng: np.random.Generator
    ) -> None:
        self.prior = prior
        self.vehicle = vehicle
        self.rng = rng
        self.altitude_m = self.config.survey_altitude_m or prior.start.altitude_m
        self.pose = start
        self._s, self._stalled, self._done = 0.0, 0, False
        self.path = Polyline(np.array([[start.x, start.y]]))
        self.path.extend(self.plan(prior, start, rng))

    def done(self) -> bool:
        return self._done

    def act(self, obs: Observation) -> Action:
        pose = self.pose = obs.pose
        p = np.array([pose.x, pose.y])
        step, look = self.vehicle.step_length_m, self.config.lookahead_m
        self._grow(self.horizon_m())  # the one place more() is asked, so replays are exact
        s = max(self._s, self.path.project(p, self._s - step, self._s + look + 2 * step))
        # A waypoint the vehicle cannot reach can hold the projection still: move past it.
        self._stalled = self._stalled + 1 if s - self._s < 0.25 * step else 0
        self._s = s
        if self._stalled >= STALL_STEPS:
            self._s, self._stalled = s + step, 0
        if self.path.length - self._s < 0.5 * step:
            self._done = True
            return HOLD
        # The carrot: ``look`` ahead along the path, moved on while it lies inside one of the
        # vehicle's turning circles (chasing it there would fly a full loop).
        ahead = look
        target = self.path.at(self._s + ahead)
        while self._in_turn_circle(p, pose.heading, target) and self._s + ahead < self.path.length:
            ahead += step
            target = self.path.at(self._s + ahead)
        if np.linalg.norm(target - p) < 1e-6:
            target = self.path.at(self.path.length)
        want = math.atan2(target[1] - p[1], target[0] - p[0])
        yaw_class = self.vehicle.actions.yaw_class_for(float(wrap_angle(want - pose.heading)))
        return Action(yaw_class, self._pitch_class(pose))

    def horizon_m(self) -> float:
        """How much path :meth:`act` wants ahead of the vehicle before it asks :meth:`more`."""
        step = self.vehicle.step_length_m
        return self.config.lookahead_m + 3 * step + 2 * turn_radius_m(self.vehicle)

    def _grow(self, ahead_m: float) -> None:
        """Ask :meth:`more` for waypoints until the path reaches ``ahead_m`` past the vehicle."""
        for _ in range(MORE_TRIES):
            if self.path.length - self._s >= ahead_m:
                return
            extra = self.more(self.rng)
            if extra is None:
                return
            self.path.extend(extra)

    def _in_turn_circle(self, p: np.ndarray, heading: float, target: np.ndarray) -> bool:
        r = turn_radius_m(self.vehicle)
        side = np.array([-math.sin(heading), math.cos(heading)]) * r
        inside = 0.8 * r
        return bool(
            np.linalg.norm(target - (p + side)) < inside
            or np.linalg.norm(target - (p - side)) < inside
        )

    def _pitch_class(self, pose: Pose) -> int:
        """Pitch class that steers the altitude (above the prior map's surface) to the target."""
        ground = float(self.prior.surface_height(pose.x, pose.y))
        error = self.altitude_m - (pose.z - ground)
        limit = math.radians(min(self.config.max_survey_pitch_deg, self.vehicle.max_pitch_deg))
        want = float(np.clip(math.atan2(error, self.config.altitude_horizon_m), -limit, limit))
        return self.vehicle.actions.pitch_class_for(want - pose.steered_pitch)
