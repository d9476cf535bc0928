"""A forward single-beam echosounder (Blue Robotics Ping2-like), ray-cast in the site.

The transducer sits on the vehicle's nose looking along the body axis (heading and pitch). Its
beam is a cone of ``beam_deg`` (full width); the sim casts a centre ray and two rings of rays in
it, marches each in short steps against the same collision surface the vehicle hits
(:meth:`SiteMap.surface_height`: seabed, OOI relief, obstacles and tank walls, plain sand beyond
the map), and reports the nearest *echo* — a ray hitting a surface within ``max_incidence_deg``
of its normal. A flat seabed seen at grazing angles scatters the pulse away and returns nothing,
which is why a level forward sonar over open sand reads "no target" while a wall or a rock ahead
echoes strongly. The water surface is not modelled (its echo would come from above the corridor
the vehicle sweeps).

A reading is ``float`` metres (an echo within ``min_m``..``max_m``, with Gaussian noise of
``noise_m + noise_frac × range``), ``math.inf`` (the device answered: no target within range) or
None (a dropout: no valid reading this time, with probability ``dropout``). The device pings at
``rate_hz``; :class:`Sonar` itself returns one reading a call, and its users space the calls
(one a control period in the benchmark, ``rate_hz`` in ``sim-vehicle``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uivnav.errors import UivnavError
from uivnav.sim.vehicle import Pose
from uivnav.sim.world import SiteMap


@dataclass(frozen=True)
class SonarConfig:
    """Ping2-like defaults: 30° beam, 0.3–50 m, 10 Hz, 0.5% range noise, 5% dropouts."""

    beam_deg: float = 30.0
    min_m: float = 0.3
    max_m: float = 50.0
    rate_hz: float = 10.0
    noise_m: float = 0.01
    noise_frac: float = 0.005
    dropout: float = 0.05
    max_incidence_deg: float = 70.0

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("beam_deg", 1.0, 90.0),
            ("min_m", 0.0, 10.0),
            ("max_m", 1.0, 200.0),
            ("rate_hz", 0.1, 100.0),
            ("noise_m", 0.0, 1.0),
            ("noise_frac", 0.0, 0.2),
            ("dropout", 0.0, 1.0),
            ("max_incidence_deg", 1.0, 90.0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and lo <= value <= hi
            ):
                raise UivnavError(
                    f"sonar {name} must be a number in [{lo:g}, {hi:g}], got {value!r}"
                )
        if not self.min_m < self.max_m:
            raise UivnavError(f"sonar min_m {self.min_m!r} must be below max_m {self.max_m!r}")


def beam_rays(beam_deg: float) -> np.ndarray:
    """Unit rays in the body frame (x forward, y left, z up) filling the cone: the axis, 6 rays
    at half the half-angle and 12 at the half-angle."""
    half = math.radians(beam_deg) / 2.0
    rays = [(1.0, 0.0, 0.0)]
    for off, count in ((half / 2.0, 6), (half, 12)):
        for k in range(count):
            phi = 2 * math.pi * k / count
            rays.append(
                (math.cos(off), math.sin(off) * math.cos(phi), math.sin(off) * math.sin(phi))
            )
    return np.array(rays)


class Sonar:
    """The simulated echosounder over one site; ``measure(pose)`` gives one reading."""

    def __init__(
        self,
        site: SiteMap,
        config: SonarConfig | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.site = site
        self.config = cfg = config or SonarConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._rays = beam_rays(cfg.beam_deg)
        res = site.resolution_m
        self._dt = min(0.5 * res, 0.1)
        self._t = np.arange(cfg.min_m, cfg.max_m + self._dt, self._dt)
        grid = site.surface_grid()
        d_row, d_col = np.gradient(grid, res)
        self._slope = (d_col, -d_row)  # dh/dx, dh/dy (row 0 is the north edge)
        self._cos_max = math.cos(math.radians(cfg.max_incidence_deg))

    def true_range(self, pose: Pose) -> float:
        """Noise-free distance to the nearest echo in the beam (inf: none within range)."""
        ch, sh = math.cos(pose.heading), math.sin(pose.heading)
        cp, sp = math.cos(pose.pitch), math.sin(pose.pitch)
        fwd = np.array([cp * ch, cp * sh, sp])
        left = np.array([-sh, ch, 0.0])
        up = np.array([-sp * ch, -sp * sh, cp])
        world = self._rays @ np.stack([fwd, left, up])  # (R, 3)
        pts = np.array([pose.x, pose.y, pose.z]) + self._t[None, :, None] * world[:, None, :]
        h = self.site.surface_height(pts[..., 0], pts[..., 1])
        below = pts[..., 2] <= h
        hit = below.any(axis=1)
        best = math.inf
        for r in np.flatnonzero(hit):
            k = int(np.argmax(below[r]))
            row, col = self.site.cell(pts[r, k, 0], pts[r, k, 1])
            normal = np.array([-self._slope[0][row, col], -self._slope[1][row, col], 1.0])
            cos_inc = abs(float(world[r] @ normal)) / float(np.linalg.norm(normal))
            if cos_inc >= self._cos_max:
                best = min(best, float(self._t[k]))
        return best

    def measure(self, pose: Pose) -> float | None:
        """One reading: metres, ``math.inf`` (no target within range) or None (dropout)."""
        cfg = self.config
        if self.rng.random() < cfg.dropout:
            return None
        r = self.true_range(pose)
        if not math.isfinite(r):
            return math.inf
        r += float(self.rng.normal(0.0, cfg.noise_m + cfg.noise_frac * r))
        return math.inf if r > cfg.max_m else max(cfg.min_m, r)
