"""Survey metrics shared by every method: path length, distance over OOI, OOI and site coverage.

* ``path_length_m``: ground track (horizontal) length of the swept path.
* ``ooi_distance_m``: ground track over OOI cells, computed exactly by splitting every path
  segment where it crosses a grid line of the class map.
* ``ooi_fraction``: ``ooi_distance_m / path_length_m``, the paper's "percentage of oysters".
* ``ooi_coverage`` / ``site_coverage``: share of the OOI cells / of all non-obstacle cells whose
  centre (at its surface height) came inside the camera's view frustum, closer than
  ``usable_range_m`` (slant range), at the pose ending any control step (and the start pose if
  :meth:`MetricsAccumulator.look` is called with it). Occlusion is ignored: a cell behind an
  obstacle or a ridge counts as seen.
* ``collisions``, ``out_of_site``: number of steps that ended in that event; ``steps``.
"""

from __future__ import annotations

import math

import numpy as np

from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig, camera_to_world
from uivnav.sim.vehicle import Pose, StepResult
from uivnav.sim.world import OBSTACLE, OOI, SiteMap


def in_view(
    dx: np.ndarray,
    dy: np.ndarray,
    dz: np.ndarray,
    heading: float,
    pitch: float,
    camera: CameraConfig,
    usable_range_m: float,
) -> np.ndarray:
    """Whether world offsets (dx, dy, dz) from the camera lie in its frustum within range."""
    rot = camera_to_world(heading, pitch, camera.tilt_down_deg)  # columns: right, down, forward
    xc = rot[0, 0] * dx + rot[1, 0] * dy + rot[2, 0] * dz
    yc = rot[0, 1] * dx + rot[1, 1] * dy + rot[2, 1] * dz
    zc = rot[0, 2] * dx + rot[1, 2] * dy + rot[2, 2] * dz
    tan_h = camera.cx / camera.fx
    tan_v = camera.cy / camera.fy
    return (
        (zc > 0)
        & (np.abs(xc) <= zc * tan_h)
        & (np.abs(yc) <= zc * tan_v)
        & (dx * dx + dy * dy + dz * dz <= usable_range_m * usable_range_m)
    )


def footprint_half_width(
    camera: CameraConfig, altitude_m: float, usable_range_m: float, step_m: float = 0.05
) -> float:
    """Half the width of the strip of flat seabed a level camera sees while flying straight.

    A point beside the track is seen once the vehicle passes it if any forward distance puts it
    in the frustum within range, so the strip's half-width is the footprint's largest lateral
    extent.
    """
    if altitude_m >= usable_range_m:
        return 0.0
    reach = math.sqrt(usable_range_m**2 - altitude_m**2)
    ahead = np.arange(0.0, reach + step_m, step_m)
    side = np.arange(0.0, reach + step_m, step_m)
    aa, ss = np.meshgrid(ahead, side)
    seen = in_view(aa, ss, np.full_like(aa, -altitude_m), 0.0, 0.0, camera, usable_range_m)
    return float(ss[seen].max()) if seen.any() else 0.0


class MetricsAccumulator:
    """Accumulates the metrics of one run; feed it every :class:`StepResult` in order."""

    def __init__(
        self, site: SiteMap, camera: CameraConfig | None = None, usable_range_m: float = 10.0
    ) -> None:
        if not usable_range_m > 0:
            raise UivnavError(f"usable_range_m must be positive, got {usable_range_m!r}")
        self.site = site
        self.camera = camera or CameraConfig()
        self.usable_range_m = float(usable_range_m)
        self._xs, self._ys = site.cell_centres()
        self._height = site.surface_grid()
        self._free = site.classes != OBSTACLE
        self._ooi = site.classes == OOI
        self._seen = np.zeros(site.classes.shape, bool)
        self.path_length_m = 0.0
        self.ooi_distance_m = 0.0
        self.collisions = 0
        self.out_of_site = 0
        self.steps = 0

    def add(self, result: StepResult) -> None:
        """Account one control step: its swept path, its events and the camera view at its end."""
        xy = np.asarray(result.path, dtype=np.float64)[:, :2]
        length, over_ooi = self._track(xy)
        self.path_length_m += length
        self.ooi_distance_m += over_ooi
        self.collisions += int(result.collided)
        self.out_of_site += int(result.out_of_site)
        self.steps += 1
        self.look(result.pose)

    def look(self, pose: Pose) -> None:
        """Mark the cells the camera sees from ``pose`` (a local window around the vehicle)."""
        res, r = self.site.resolution_m, self.usable_range_m
        c0 = max(0, int((pose.x - r) / res))
        c1 = min(self.site.cols, int(math.ceil((pose.x + r) / res)) + 1)
        top = self.site.rows - 1 - int(math.floor((pose.y + r) / res))
        bottom = self.site.rows - 1 - int(math.floor((pose.y - r) / res))
        r0, r1 = max(0, top), min(self.site.rows, bottom + 1)
        if c0 >= c1 or r0 >= r1:
            return
        dx = (self._xs[c0:c1] - pose.x)[None, :]
        dy = (self._ys[r0:r1] - pose.y)[:, None]
        dz = self._height[r0:r1, c0:c1] - pose.z
        dx, dy = np.broadcast_to(dx, dz.shape), np.broadcast_to(dy, dz.shape)
        seen = in_view(dx, dy, dz, pose.heading, pose.pitch, self.camera, r)
        self._seen[r0:r1, c0:c1] |= seen

    def _track(self, xy: np.ndarray) -> tuple[float, float]:
        """Ground-track length of a polyline and the part of it over OOI cells (exact)."""
        if len(xy) < 2:
            return 0.0, 0.0
        res = self.site.resolution_m
        p0, p1 = xy[:-1], xy[1:]
        seg_len = np.linalg.norm(p1 - p0, axis=1)
        # Split segments into pieces no longer than half a cell: each then crosses at most one
        # vertical and one horizontal grid line.
        n = np.maximum(1, np.ceil(seg_len / (0.5 * res)).astype(int))
        idx = np.repeat(np.arange(len(p0)), n)
        k = np.arange(idx.size) - np.repeat(np.cumsum(n) - n, n)
        a = p0[idx] + (p1 - p0)[idx] * (k / n[idx])[:, None]
        b = p0[idx] + (p1 - p0)[idx] * ((k + 1) / n[idx])[:, None]
        piece = seg_len[idx] / n[idx]
        cuts = [np.zeros(idx.size), np.ones(idx.size)]
        for axis in (0, 1):
            ga, gb = np.floor(a[:, axis] / res), np.floor(b[:, axis] / res)
            d = b[:, axis] - a[:, axis]
            line = np.maximum(ga, gb) * res
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(ga != gb, (line - a[:, axis]) / d, 1.0)
            cuts.append(np.clip(t, 0.0, 1.0))
        t = np.sort(np.stack(cuts, axis=1), axis=1)  # (pieces, 4): 0, t1, t2, 1
        over = 0.0
        for j in range(3):
            frac = t[:, j + 1] - t[:, j]
            mid = a + (b - a) * ((t[:, j] + t[:, j + 1]) / 2.0)[:, None]
            is_ooi = self.site.class_at(mid[:, 0], mid[:, 1]) == OOI
            over += float((frac * piece)[is_ooi].sum())
        return float(seg_len.sum()), over

    def summary(self) -> dict:
        """The run's metrics (plain Python numbers)."""
        n_ooi = int(self._ooi.sum())
        n_free = int(self._free.sum())
        length = self.path_length_m
        return {
            "path_length_m": float(length),
            "ooi_distance_m": float(self.ooi_distance_m),
            "ooi_fraction": float(self.ooi_distance_m / length) if length > 0 else 0.0,
            "ooi_coverage": float((self._seen & self._ooi).sum() / n_ooi) if n_ooi else 0.0,
            "site_coverage": float((self._seen & self._free).sum() / n_free) if n_free else 0.0,
            "collisions": int(self.collisions),
            "out_of_site": int(self.out_of_site),
            "steps": int(self.steps),
        }

    @property
    def seen(self) -> np.ndarray:
        """Boolean grid of the cells seen so far (read-only view)."""
        view = self._seen.view()
        view.flags.writeable = False
        return view
