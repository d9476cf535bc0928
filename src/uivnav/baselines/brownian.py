"""Brownian-bridge (BB) random walk: successive bridges between random waypoints in the site.

Each leg runs from the walker's last waypoint ``a`` to a target ``b`` drawn uniformly in the
site shrunk by ``edge_margin_m`` (default: the turn radius plus a metre, so the follower has room
to turn back). With ``T`` the straight-line distance |b − a| (metres stand in for time) and
``W`` a 2-D Brownian motion of variance ``sigma_m² · t`` per axis, the leg is

    B(t) = a + W(t) − (t/T)·W(T) + (t/T)·(b − a),   0 ≤ t ≤ T,

sampled every ``spacing_m`` of ``t``: it starts at ``a``, ends exactly at ``b``, has mean
``a + (t/T)(b − a)`` and variance ``sigma_m² · t(T − t)/T`` per axis. Sampled waypoints are
clipped into the shrunk site.

Obstacles, as a naive walker treats them (it knows the obstacle map but plans nothing around
it): targets closer than ``obstacle_margin_m`` to an obstacle are redrawn, and a bridge waypoint
is skipped when the straight leg to it from the last kept waypoint comes that close to one; the
next bridge starts at the last kept waypoint. The vehicle cuts corners when it turns, so it can
still graze an obstacle; the run then ends as a collision. The walk never ends by itself: it
flies until the distance budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uivnav.baselines.follower import FollowerConfig, WaypointFollower, turn_radius_m
from uivnav.baselines.lattice import Clearance
from uivnav.errors import UivnavError
from uivnav.sim.vehicle import Pose
from uivnav.sim.world import SiteMap


def brownian_bridge(
    a, b, duration: float, n: int, sigma: float, rng: np.random.Generator
) -> np.ndarray:
    """``n + 1`` samples (at t = k·duration/n) of a 2-D Brownian bridge from ``a`` to ``b``."""
    if n < 1 or duration <= 0:
        raise UivnavError(f"a bridge needs n ≥ 1 and duration > 0, got n={n}, duration={duration}")
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = np.linspace(0.0, duration, n + 1)[:, None]
    steps = rng.normal(0.0, sigma * math.sqrt(duration / n), size=(n, 2))
    w = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return a + w - (t / duration) * w[-1] + (t / duration) * (b - a)


@dataclass(frozen=True)
class BBConfig:
    """Random-walk settings; the defaults run."""

    sigma_m: float = 1.0  # diffusion: standard deviation per axis after 1 m of bridge time
    spacing_m: float = 4.0  # bridge sampled every this much of its straight-line length
    min_leg_m: float = 8.0  # targets at least this far from the last waypoint (when possible)
    edge_margin_m: float | None = None  # None: turn radius + 1 m
    obstacle_margin_m: float = 2.0
    follower: FollowerConfig = field(default_factory=FollowerConfig)

    def __post_init__(self) -> None:
        if self.sigma_m < 0:
            raise UivnavError(f"sigma_m must be non-negative, got {self.sigma_m}")
        if self.spacing_m <= 0:
            raise UivnavError(f"spacing_m must be positive, got {self.spacing_m}")
        if self.min_leg_m < 0:
            raise UivnavError(f"min_leg_m must be non-negative, got {self.min_leg_m}")
        if self.edge_margin_m is not None and self.edge_margin_m < 0:
            raise UivnavError(f"edge_margin_m must be non-negative, got {self.edge_margin_m}")
        if self.obstacle_margin_m < 0:
            raise UivnavError(f"obstacle_margin_m must be non-negative, got {self.obstacle_margin_m}")


class BrownianBridgeController(WaypointFollower):
    """Flies an endless chain of Brownian bridges between random targets (module docstring)."""

    name = "bb"

    def __init__(self, config: BBConfig | None = None) -> None:
        self.bb = config or BBConfig()
        super().__init__(config=self.bb.follower)

    def plan(self, prior: SiteMap, start: Pose, rng: np.random.Generator) -> np.ndarray:
        margin = self.bb.edge_margin_m
        if margin is None:
            margin = turn_radius_m(self.vehicle) + 1.0
        margin = min(margin, 0.45 * prior.width_m, 0.45 * prior.height_m)
        self.box = (margin, margin, prior.width_m - margin, prior.height_m - margin)
        self.clearance = Clearance(prior)
        self.targets = []
        self._last = self._start = np.array([start.x, start.y])
        self._start_clear = self.clearance.at(start.x, start.y)
        return self.more(rng)

    def _draw_target(self, rng: np.random.Generator) -> np.ndarray:
        x0, y0, x1, y1 = self.box
        fallback = None
        for _ in range(200):
            p = rng.uniform((x0, y0), (x1, y1))
            if self.clearance.at(*p) < self.bb.obstacle_margin_m:
                continue
            if np.linalg.norm(p - self._last) >= self.bb.min_leg_m:
                return p
            fallback = p
        return fallback if fallback is not None else np.array([(x0 + x1) / 2, (y0 + y1) / 2])

    def more(self, rng: np.random.Generator) -> np.ndarray:
        """The next bridge's waypoints, from the last kept waypoint to a new random target."""
        target = self._draw_target(rng)
        self.targets.append(target)
        duration = max(float(np.linalg.norm(target - self._last)), 1e-6)
        n = max(1, math.ceil(duration / self.bb.spacing_m))
        points = brownian_bridge(self._last, target, duration, n, self.bb.sigma_m, rng)[1:]
        x0, y0, x1, y1 = self.box
        kept = []
        for p in np.clip(points, (x0, y0), (x1, y1)):
            if self._leg_clear(self._last, p):
                kept.append(p)
                self._last = p
        return np.array(kept).reshape(-1, 2)

    def _leg_clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight leg a→b keeps the margin (near a start closer to an obstacle than
        the margin, a metre per metre from the start less)."""
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / 0.25))
        for k in range(1, n + 1):
            p = a + (b - a) * k / n
            need = min(self.bb.obstacle_margin_m, self._start_clear + float(np.linalg.norm(p - self._start)))
            if self.clearance.at(*p) < need:
                return False
        return True
