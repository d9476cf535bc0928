"""Brownian-bridge (BB) random walk: successive bridges between random waypoints in the site.

Each leg runs from the walker's last waypoint ``a`` to a target ``b`` drawn uniformly in the
site shrunk by ``edge_margin_m`` (default: the turn radius plus a metre). With ``T`` the
straight-line distance |b − a| (metres stand in for time) and ``W`` a 2-D Brownian motion of
variance ``sigma_m² · t`` per axis, the leg is

    B(t) = a + W(t) − (t/T)·W(T) + (t/T)·(b − a),   0 ≤ t ≤ T,

sampled every ``spacing_m`` of ``t``: it starts at ``a``, ends exactly at ``b``, has mean
``a + (t/T)(b − a)`` and variance ``sigma_m² · t(T − t)/T`` per axis. Samples are clipped into
the shrunk site. The follower flies the legs with the same turn limits as every method.

Obstacles, as a naive walker treats them (it knows the obstacle map and plans nothing around
it): targets closer than ``obstacle_margin_m`` to an obstacle are redrawn, and before a new
leg is taken the walker flies it in its head (the follower on the prior map, from the current
pose to the leg's end): a leg that would come closer than ``obstacle_margin_m`` to an obstacle
or the site edge, or that ends where the vehicle could not fly a full turning circle clear of
them, is thrown away and a new target drawn, up to ``tries`` times. When every try fails the
walker flies one loop on a clear turning circle at the end of its path and tries again from
there; if no loop is clear either it takes the leg that got furthest, and may hit what it was
heading for (the run then ends as a collision).
The walk never ends by itself: it flies until the distance budget.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from uivnav.baselines.follower import FollowerConfig, Polyline, WaypointFollower, turn_radius_m
from uivnav.baselines.lattice import Clearance
from uivnav.errors import UivnavError
from uivnav.sim.controller import Observation
from uivnav.sim.vehicle import Pose, step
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
    obstacle_margin_m: float = 1.0
    tries: int = 20  # targets drawn per leg before the walker takes the best it found
    follower: FollowerConfig = field(default_factory=lambda: FollowerConfig(lookahead_m=3.0))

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
            raise UivnavError(
                f"obstacle_margin_m must be non-negative, got {self.obstacle_margin_m}"
            )
        if self.tries < 1:
            raise UivnavError(f"tries must be at least 1, got {self.tries}")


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
        self.targets: list[np.ndarray] = []
        self.rejected = self.circles = 0
        self._last = self._start = np.array([start.x, start.y])
        self._start_clear = self.clearance.at(start.x, start.y)
        return self.more(rng)

    def more(self, rng: np.random.Generator) -> np.ndarray:
        """The next leg's waypoints: the first random bridge the walker would fly clear of
        obstacles and the edge, else a clear loop, else the bridge that got furthest."""
        best = None
        for _ in range(self.bb.tries):
            target = self._draw_target(rng)
            points = self._bridge(target, rng)
            flown, end = self._rehearse(points)
            if end is not None and self._circle(end) is not None:
                self.targets.append(target)
                self._last = target
                return points
            self.rejected += 1
            if best is None or flown > best[0]:
                best = (flown, target, points)
        _, end = self._rehearse(np.zeros((0, 2)))
        loop = None if end is None else self._circle(end)
        if loop is not None and self._rehearse(loop)[1] is not None:
            self.circles += 1
            self._last = loop[-1]
            return loop
        _, target, points = best
        self.targets.append(target)
        self._last = target
        return points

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

    def _bridge(self, target: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        duration = max(float(np.linalg.norm(target - self._last)), 1e-6)
        n = max(1, math.ceil(duration / self.bb.spacing_m))
        points = brownian_bridge(self._last, target, duration, n, self.bb.sigma_m, rng)[1:]
        x0, y0, x1, y1 = self.box
        return np.clip(points, (x0, y0), (x1, y1))

    def _rehearse(self, points: np.ndarray) -> tuple[float, Pose | None]:
        """Fly the current path plus ``points`` in the head, from the current pose, to its end:
        (metres flown, the end pose, or None when the flight broke the margin)."""
        sim = copy.copy(self)
        sim.path = Polyline(self.path.points)
        sim.path.extend(points)
        sim.more = lambda rng: None
        pose, flown = self.pose, 0.0
        start_clear, start = self._start_clear, self._start
        margin = self.bb.obstacle_margin_m
        remaining = sim.path.length - self._s
        for _ in range(int(3 * remaining / self.vehicle.step_length_m) + 10):
            action = WaypointFollower.act(sim, Observation(pose, 0, flown))
            if sim.done():
                break
            result = step(self.prior, pose, action, self.vehicle)
            if result.collided or result.out_of_site:  # its waypoints stay on the map
                return flown, None
            for x, y in result.path[::5, :2]:
                need = min(margin, start_clear + math.hypot(x - start[0], y - start[1]))
                if self.clearance.at(x, y) < need:
                    return flown, None
            pose, flown = result.pose, flown + result.distance_m
        return flown, pose

    def _circle(self, pose: Pose) -> np.ndarray | None:
        """Waypoints of one full loop on a turning circle at ``pose`` that keeps the margin
        everywhere (left circle first), or None when neither does."""
        radius = 1.1 * turn_radius_m(self.vehicle)
        p = np.array([pose.x, pose.y])
        normal = np.array([-math.sin(pose.heading), math.cos(pose.heading)])
        for side in (1.0, -1.0):
            centre = p + side * radius * normal
            start = math.atan2(p[1] - centre[1], p[0] - centre[0])
            angles = start + side * np.linspace(0.0, 2 * math.pi, 25)[1:]
            loop = centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
            if all(self.clearance.at(x, y) >= self.bb.obstacle_margin_m for x, y in loop):
                return loop
        return None
