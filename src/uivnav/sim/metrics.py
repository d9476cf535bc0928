"""Survey metrics shared by every method, under the survey protocol of docs/design.md.

* ``path_length_m``: ground track (horizontal) length of the swept path; ``outside_m`` the part of
  it beyond the site map (the world goes on there as plain sand).
* ``ooi_distance_m``: ground track over OOI cells, computed exactly by splitting every path
  segment where it crosses a grid line of the class map.
* ``ooi_fraction``: ``ooi_distance_m / max(path_length_m, budget_m)``, the paper's "percentage of
  oysters" that a short flight cannot inflate; empty (None) for a run that collided.
* ``ooi_imaged_share`` / ``site_coverage``: share of the OOI cells / of all non-obstacle cells
  whose surface point came inside the camera's view frustum, closer than ``usable_range_m``
  (slant range) and not hidden behind anything taller on the line of sight (obstacles, reef
  relief), at the pose ending any control step (and the start pose). Empty (None) when the site
  has no such cells.
* ``distance_to_50_m`` / ``_80_m`` / ``_90_m``: ground track flown when the imaged share first
  reached 50 / 80 / 90 % (None when never); :attr:`MetricsAccumulator.curve` holds the curve.
* ``collisions``, ``out_of_site`` (steps that swept beyond the map), ``steps``.
* ``pitch_extreme_share`` / ``pitch_flip_share`` / ``pitch_max_deg`` (:func:`pitch_metrics`):
  how the run pitched, per control period — porpoising shows as extremes and flips.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from uivnav.actions import N_CLASSES
from uivnav.errors import require_budget, require_positive
from uivnav.sim.camera import CameraConfig, camera_to_world
from uivnav.sim.vehicle import Pose, StepResult
from uivnav.sim.world import OBSTACLE, OOI, SiteMap

SHARE_MILESTONES = (50, 80, 90)  # distance_to_{p}_m: ground track when p % of the OOI was imaged
PITCH_FLIP_CLASSES = 4  # pitch_flip_share: consecutive periods whose pitch classes differ this much
OCCLUSION_EPS_M = 0.02  # a line of sight passes this close over a surface and still sees past it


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


@njit(cache=True)
def _look(seen, height, r0, r1, c0, c1, res, rows, origin, rot, tan_h, tan_v, range_m, eps):
    """Mark the unseen cells of window [r0:r1, c0:c1] whose surface point is in the frustum,
    within range and visible from ``origin`` (x, y, z): the line of sight is marched in half-cell
    steps and is blocked where the surface rises above it (the last cell before the target, the
    target's own relief, is not tested)."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    for r in range(r0, r1):
        ty = (rows - 1 - r + 0.5) * res
        for c in range(c0, c1):
            if seen[r, c]:
                continue
            tx = (c + 0.5) * res
            dx, dy, dz = tx - ox, ty - oy, height[r, c] - oz
            zc = rot[0, 2] * dx + rot[1, 2] * dy + rot[2, 2] * dz
            if zc <= 0.0 or dx * dx + dy * dy + dz * dz > range_m * range_m:
                continue
            xc = rot[0, 0] * dx + rot[1, 0] * dy + rot[2, 0] * dz
            yc = rot[0, 1] * dx + rot[1, 1] * dy + rot[2, 1] * dz
            if abs(xc) > zc * tan_h or abs(yc) > zc * tan_v:
                continue
            ground = math.sqrt(dx * dx + dy * dy)
            n = int(ground / (0.5 * res))
            visible = True
            for k in range(1, n - 1):
                t = k / n
                sx, sy = ox + t * dx, oy + t * dy
                cc = int(math.floor(sx / res))
                rr = rows - 1 - int(math.floor(sy / res))
                if 0 <= rr < height.shape[0] and 0 <= cc < height.shape[1]:
                    if height[rr, cc] > oz + t * dz + eps:
                        visible = False
                        break
            if visible:
                seen[r, c] = True


class MetricsAccumulator:
    """Accumulates the metrics of one run; feed it every :class:`StepResult` in order.

    ``budget_m`` is the run's distance budget: ``ooi_fraction`` is taken over at least that."""

    def __init__(
        self,
        site: SiteMap,
        camera: CameraConfig | None = None,
        usable_range_m: float = 10.0,
        budget_m: float | None = None,
    ) -> None:
        require_positive(usable_range_m, "usable_range_m")
        if budget_m is not None:
            require_budget(budget_m)
        self.site = site
        self.camera = camera or CameraConfig()
        self.usable_range_m = float(usable_range_m)
        self.budget_m = budget_m
        self._height = np.ascontiguousarray(site.surface_grid(), dtype=np.float64)
        self._free = site.classes != OBSTACLE
        self._ooi = site.classes == OOI
        self._n_ooi = int(self._ooi.sum())
        self._seen = np.zeros(site.classes.shape, bool)
        self.path_length_m = 0.0
        self.ooi_distance_m = 0.0
        self.outside_m = 0.0
        self.collisions = 0
        self.out_of_site = 0
        self.steps = 0
        self._curve: list[tuple[float, float]] = []
        self._reached: dict[int, float] = {}

    def add(self, result: StepResult) -> None:
        """Account one control step: its swept path, its events and the camera view at its end."""
        xy = np.asarray(result.path, dtype=np.float64)[:, :2]
        length, over_ooi, outside = self._track(xy)
        self.path_length_m += length
        self.ooi_distance_m += over_ooi
        self.outside_m += outside
        self.collisions += int(result.collided)
        self.out_of_site += int(result.out_of_site)
        self.steps += 1
        self.look(result.pose)

    def look(self, pose: Pose) -> None:
        """Mark the cells the camera sees from ``pose`` (a local window around the vehicle) and
        add a point to the coverage curve."""
        res, r = self.site.resolution_m, self.usable_range_m
        c0 = max(0, int((pose.x - r) / res))
        c1 = min(self.site.cols, int(math.ceil((pose.x + r) / res)) + 1)
        top = self.site.rows - 1 - int(math.floor((pose.y + r) / res))
        bottom = self.site.rows - 1 - int(math.floor((pose.y - r) / res))
        r0, r1 = max(0, top), min(self.site.rows, bottom + 1)
        if c0 < c1 and r0 < r1:
            rot = np.ascontiguousarray(
                camera_to_world(pose.heading, pose.pitch, self.camera.tilt_down_deg), np.float64
            )
            _look(
                self._seen,
                self._height,
                r0,
                r1,
                c0,
                c1,
                float(res),
                self.site.rows,
                np.array([pose.x, pose.y, pose.z], np.float64),
                rot,
                self.camera.cx / self.camera.fx,
                self.camera.cy / self.camera.fy,
                r,
                OCCLUSION_EPS_M,
            )
        share = self.imaged_share
        self._curve.append((self.path_length_m, share))
        for p in SHARE_MILESTONES:
            if p not in self._reached and share >= p / 100.0 - 1e-12:
                self._reached[p] = self.path_length_m

    @property
    def imaged_share(self) -> float:
        """Share of the site's OOI cells imaged so far (NaN for a site without OOI)."""
        if not self._n_ooi:
            return math.nan
        return float((self._seen & self._ooi).sum() / self._n_ooi)

    @property
    def curve(self) -> np.ndarray:
        """The coverage curve: rows (ground track flown, imaged share), one a look, in order."""
        return np.array(self._curve, dtype=np.float64).reshape(-1, 2)

    def _track(self, xy: np.ndarray) -> tuple[float, float, float]:
        """Ground-track length of a polyline, the part of it over OOI cells (exact) and the part
        beyond the site map."""
        if len(xy) < 2:
            return 0.0, 0.0, 0.0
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
        over = outside = 0.0
        for j in range(3):
            frac = t[:, j + 1] - t[:, j]
            mid = a + (b - a) * ((t[:, j] + t[:, j + 1]) / 2.0)[:, None]
            is_ooi = self.site.class_at(mid[:, 0], mid[:, 1]) == OOI
            over += float((frac * piece)[is_ooi].sum())
            outside += float((frac * piece)[~self.site.inside(mid[:, 0], mid[:, 1])].sum())
        return float(seg_len.sum()), over, outside

    def summary(self) -> dict:
        """The run's metrics (plain Python numbers; None where a metric is empty)."""
        n_free = int(self._free.sum())
        scored = max(self.path_length_m, self.budget_m or 0.0)
        if self.collisions:
            fraction = math.nan
        else:
            fraction = self.ooi_distance_m / scored if scored > 0 else 0.0
        out = {
            "path_length_m": float(self.path_length_m),
            "ooi_distance_m": float(self.ooi_distance_m),
            "ooi_fraction": float(fraction),
            "ooi_imaged_share": self.imaged_share,
            "site_coverage": float((self._seen & self._free).sum() / n_free)
            if n_free
            else math.nan,
        }
        for p in SHARE_MILESTONES:
            out[f"distance_to_{p}_m"] = float(self._reached.get(p, math.nan))
        out.update(
            outside_m=float(self.outside_m),
            collisions=int(self.collisions),
            out_of_site=int(self.out_of_site),
            steps=int(self.steps),
        )
        return {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in out.items()}

    @property
    def seen(self) -> np.ndarray:
        """Boolean grid of the cells seen so far (read-only view)."""
        view = self._seen.view()
        view.flags.writeable = False
        return view


def pitch_metrics(actions: np.ndarray, poses: np.ndarray) -> dict:
    """How a run pitched, per control period: ``pitch_extreme_share`` (periods with the hardest
    pitch class, 0 or 6), ``pitch_flip_share`` (consecutive periods whose pitch classes differ
    by :data:`PITCH_FLIP_CLASSES` or more: porpoising) and ``pitch_max_deg`` (the largest body
    pitch flown, either sign). ``actions`` S×2 (yaw, pitch classes), ``poses`` (S+1)×5."""
    pitch = np.asarray(actions, dtype=np.int64).reshape(-1, 2)[:, 1]
    out: dict = {"pitch_extreme_share": None, "pitch_flip_share": None}
    if len(pitch):
        out["pitch_extreme_share"] = float(np.isin(pitch, (0, N_CLASSES - 1)).mean())
    if len(pitch) > 1:
        out["pitch_flip_share"] = float((np.abs(np.diff(pitch)) >= PITCH_FLIP_CLASSES).mean())
    body = np.asarray(poses, dtype=np.float64).reshape(-1, 5)[:, 4]
    out["pitch_max_deg"] = float(np.degrees(np.abs(body).max())) if len(body) else None
    return out
