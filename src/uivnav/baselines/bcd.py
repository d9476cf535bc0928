"""Boustrophedon cell decomposition (BCD) coverage: the lawnmower a survey operator would fly.

The planner knows what an operator knows (:func:`uivnav.sim.controller.prior_knowledge`): the
site rectangle and the obstacles, never the OOI. It

1. builds the free region with shapely: the site rectangle shrunk by ``clearance_m``, minus the
   obstacle cells (merged into polygons) inflated by ``clearance_m``;
2. lays lanes along the site's longer side, evenly spaced across it no wider apart than the
   camera's ground swath at survey altitude within the usable range times ``1 - overlap``
   (:func:`uivnav.sim.metrics.footprint_half_width`), and cuts each lane into the intervals
   that lie in the free region. Where the lane grid lies relative to the reef is arbitrary for
   a planner that does not know the OOI, and with lanes ~10 m apart it decides what share of
   the path lies over narrow reefs; so the grid's offset (``lane_phase``) is drawn from the
   run's seed, and BCD's mean over seeds is not biased by one lucky or unlucky offset (a lane
   is added at an edge the shifted grid would leave uncovered);
3. decomposes the lanes into boustrophedon cells: an interval continues the cell of the
   interval on the previous lane when each is the other's only overlapping neighbour; a split or
   merge of the free slice (an obstacle's critical point) starts new cells;
4. visits the cells greedily (nearest entry corner next), flying each cell's lanes back and
   forth;
5. joins consecutive lanes, and the start pose to the first lane, with transits planned over the
   vehicle's own motion primitives (:mod:`uivnav.baselines.lattice`): a transit may leave a
   lane before its end (each metre left unflown costs twice a metre of transit), so lanes end
   as late as the turn radius (≈ 3.8 m) and the obstacles inflated by the clearance allow, and
   it joins the next lane in its first half. A lane the vehicle could not turn round from (a
   short stub ending at the edge) is not entered unless it is the last; lanes no transit
   reaches are skipped;
6. checks what the camera would see along the plan (the metrics' view model) and, while that is
   under ``coverage_target`` of the free seabed, adds a transit to a pose that sees the nearest
   unseen patch of at least ``min_hole_m2``.

The path is flown by the :class:`~uivnav.baselines.follower.WaypointFollower` at the survey
altitude; the plan is complete when the path ends (``done()``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy import ndimage
from shapely.geometry import LineString, box

from uivnav.baselines.follower import FollowerConfig, WaypointFollower
from uivnav.baselines.lattice import Clearance, lattice_transit
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.metrics import MetricsAccumulator, footprint_half_width, in_view
from uivnav.sim.vehicle import Pose, VehicleConfig
from uivnav.sim.world import OBSTACLE, SiteMap

ESCAPE_EXPANSIONS = 8000  # search budget for "can the vehicle turn round from this lane?"


@dataclass(frozen=True)
class BCDConfig:
    """Coverage-planner settings; the defaults run."""

    usable_range_m: float = 10.0  # imaging range the lane spacing is derived from
    overlap: float = 0.2  # share of the swath neighbouring lanes overlap by
    lane_spacing_m: float | None = None  # None: from the camera footprint
    lane_phase: float | None = None  # lane grid offset, share of a spacing; None: from the seed
    clearance_m: float = 1.5  # every planned point keeps this far from obstacles and the edge
    lane_axis: str = "auto"  # "x" (lanes run east-west), "y", or "auto": the longer side
    min_lane_m: float = 2.0  # shorter free intervals are not flown as lanes
    max_expansions: int = 40000  # lattice search budget per transit
    coverage_target: float = 0.96  # below this predicted site coverage, holes get visits
    min_hole_m2: float = 2.0  # smaller unseen patches get no visit
    max_repairs: int = 12
    follower: FollowerConfig = field(default_factory=FollowerConfig)

    def __post_init__(self) -> None:
        if self.usable_range_m <= 0:
            raise UivnavError(f"usable_range_m must be positive, got {self.usable_range_m}")
        if not 0 <= self.overlap < 1:
            raise UivnavError(f"overlap must be in [0, 1), got {self.overlap}")
        if self.lane_phase is not None and not 0 <= self.lane_phase < 1:
            raise UivnavError(f"lane_phase must be in [0, 1), got {self.lane_phase}")
        if self.lane_spacing_m is not None and self.lane_spacing_m <= 0:
            raise UivnavError(f"lane_spacing_m must be positive, got {self.lane_spacing_m}")
        if not 0 < self.clearance_m <= 10:
            raise UivnavError(f"clearance_m must be in (0, 10], got {self.clearance_m}")
        if self.lane_axis not in ("x", "y", "auto"):
            raise UivnavError(f"lane_axis must be x, y or auto, got {self.lane_axis!r}")
        if self.min_lane_m <= 0:
            raise UivnavError(f"min_lane_m must be positive, got {self.min_lane_m}")
        if not 0 <= self.coverage_target <= 1:
            raise UivnavError(f"coverage_target must be in [0, 1], got {self.coverage_target}")
        if self.min_hole_m2 <= 0:
            raise UivnavError(f"min_hole_m2 must be positive, got {self.min_hole_m2}")
        if self.max_repairs < 0:
            raise UivnavError(f"max_repairs must be non-negative, got {self.max_repairs}")
        if self.max_expansions < 100:
            raise UivnavError(f"max_expansions must be at least 100, got {self.max_expansions}")


@dataclass
class Lane:
    """A straight lane at ``across`` between along-coordinates ``lo`` and ``hi``."""

    across: float
    lo: float
    hi: float


def class_region(site: SiteMap, cls: int):
    """The cells of class ``cls`` as one shapely geometry (world metres), or None when there
    are none."""
    mask = site.classes == cls
    if not mask.any():
        return None
    res = site.resolution_m
    boxes = []
    for row in np.flatnonzero(mask.any(axis=1)):
        line = np.r_[False, mask[row], False].astype(np.int8)
        edges = np.flatnonzero(np.diff(line))
        y1 = (site.rows - row) * res
        boxes.extend(
            box(a * res, y1 - res, b * res, y1)
            for a, b in zip(edges[::2], edges[1::2], strict=True)
        )
    return shapely.union_all(boxes)


def free_region(site: SiteMap, clearance_m: float):
    """Site rectangle shrunk by ``clearance_m`` minus the obstacles inflated by it."""
    region = box(clearance_m, clearance_m, site.width_m - clearance_m, site.height_m - clearance_m)
    obstacles = class_region(site, OBSTACLE)
    if obstacles is not None:
        region = region.difference(obstacles.buffer(clearance_m, quad_segs=8))
    return region


def lane_spacing(config: BCDConfig, camera: CameraConfig, altitude_m: float) -> float:
    """Lane spacing: the swath width at survey altitude within the usable range, less overlap."""
    if config.lane_spacing_m is not None:
        return config.lane_spacing_m
    half = footprint_half_width(camera, altitude_m, config.usable_range_m)
    if half <= 0:
        raise UivnavError(
            f"BCD: the camera sees no seabed within {config.usable_range_m} m from "
            f"{altitude_m} m altitude; lower the survey altitude or set lane_spacing_m"
        )
    return 2.0 * half * (1.0 - config.overlap)


def lane_positions(lo: float, hi: float, spacing: float, phase: float, reach: float) -> list:
    """Across-coordinates of the lanes: ``n`` evenly spaced no more than ``spacing`` apart,
    shifted by ``phase`` (0..1) of their spacing, plus a lane at an edge that would otherwise lie
    further than ``reach`` from the nearest lane."""
    n = max(1, math.ceil((hi - lo) / spacing))
    gap = (hi - lo) / n
    positions = [lo + (i + phase) * gap for i in range(n)]
    if positions[0] - lo > reach:
        positions.insert(0, lo)
    if hi - positions[-1] > reach:
        positions.append(hi)
    return positions


def decompose(
    region, along_x: bool, spacing: float, min_lane_m: float, phase: float = 0.5, reach=None
) -> list[list[Lane]]:
    """Lanes across ``region`` (see :func:`lane_positions`; ``reach`` defaults to half the
    spacing), cut to the region and grouped into boustrophedon cells."""
    if region.is_empty:
        return []
    x0, y0, x1, y1 = region.bounds
    (a0, a1), (c0, c1) = ((x0, x1), (y0, y1)) if along_x else ((y0, y1), (x0, x1))
    reach = 0.5 * spacing if reach is None else reach
    lanes: list[list[Lane]] = []
    for c in lane_positions(c0, c1, spacing, phase, reach):
        line = LineString([(a0 - 1, c), (a1 + 1, c)] if along_x else [(c, a0 - 1), (c, a1 + 1)])
        parts = []
        cut = line.intersection(region)
        for geom in getattr(cut, "geoms", [cut]):
            if isinstance(geom, LineString) and geom.length >= min_lane_m:
                coords = np.asarray(geom.coords)[:, 0 if along_x else 1]
                parts.append(Lane(c, float(coords.min()), float(coords.max())))
        lanes.append(sorted(parts, key=lambda lane: lane.lo))
    cells: list[list[Lane]] = []
    owner: dict[int, int] = {}  # id(lane) -> cell index
    for i, row in enumerate(lanes):
        prev = lanes[i - 1] if i else []
        for lane in row:
            touching = [p for p in prev if min(p.hi, lane.hi) > max(p.lo, lane.lo)]
            if len(touching) == 1:
                back = [q for q in row if min(q.hi, touching[0].hi) > max(q.lo, touching[0].lo)]
                if back == [lane]:
                    cell = owner[id(touching[0])]
                    cells[cell].append(lane)
                    owner[id(lane)] = cell
                    continue
            owner[id(lane)] = len(cells)
            cells.append([lane])
    return cells


class BCDPlanner:
    """Turns a prior site map into the waypoints of a complete-coverage lawnmower."""

    def __init__(self, config: BCDConfig | None = None, camera: CameraConfig | None = None) -> None:
        self.config = config or BCDConfig()
        self.camera = camera or CameraConfig()

    def plan(
        self, prior: SiteMap, start: Pose, vehicle: VehicleConfig, rng: np.random.Generator
    ) -> np.ndarray:
        """Waypoints (K×2, metres) from ``start`` over every reachable lane, then the holes;
        ``rng`` draws the lane phase unless the config fixes it."""
        cfg = self.config
        self.prior, self.vehicle = prior, vehicle
        self.altitude = cfg.follower.survey_altitude_m or prior.start.altitude_m
        self.spacing = lane_spacing(cfg, self.camera, self.altitude)
        self.along_x = cfg.lane_axis == "x" or (
            cfg.lane_axis == "auto" and prior.width_m >= prior.height_m
        )
        region = free_region(prior, cfg.clearance_m)
        self.phase = float(rng.uniform()) if cfg.lane_phase is None else cfg.lane_phase
        reach = 0.9 * self.spacing / (2.0 * (1.0 - cfg.overlap))  # 0.9 × the half swath
        self.cells = decompose(
            region, self.along_x, self.spacing, cfg.min_lane_m, self.phase, reach
        )
        self.clearance = Clearance(prior)
        self.delta = math.radians(vehicle.actions.yaw_delta_deg)
        self.heading_base = start.heading % self.delta
        self.skipped_lanes = 0
        self.repairs = self.failed_repairs = 0
        self._points = [np.array([[start.x, start.y]])]
        self._headings = [np.array([start.heading])]
        self._pose = (start.x, start.y, start.heading)
        self._lane = None  # the lane being flown: (Lane, direction ±1, along-coordinate joined)
        remaining = list(range(len(self.cells)))
        while remaining:
            index, reverse, direction = self._nearest_entry(remaining)
            remaining.remove(index)
            lanes = self.cells[index][::-1] if reverse else self.cells[index]
            for i, lane in enumerate(lanes):
                flown = self._join_lane(lane, direction) or self._join_lane(lane, -direction)
                if flown is None and not remaining and i == len(lanes) - 1:  # the last may end
                    flown = self._join_lane(lane, direction, False) or self._join_lane(
                        lane, -direction, False
                    )
                if flown is None:
                    self.skipped_lanes += 1
                else:
                    direction = -flown
        self._fill_holes()
        self._finish_lane()
        points = np.vstack(self._points)
        self.headings = np.concatenate(self._headings)
        self.length_m = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
        return points

    # --- geometry helpers --------------------------------------------------------------------
    def _xy(self, across: float, along: float) -> tuple[float, float]:
        return (along, across) if self.along_x else (across, along)

    def _lane_heading(self, direction: int) -> float:
        if self.along_x:
            return 0.0 if direction > 0 else math.pi
        return math.pi / 2 if direction > 0 else -math.pi / 2

    def _lane_points(self, lane: Lane, direction: int, start: float, stop: float) -> np.ndarray:
        n = max(1, math.ceil(abs(stop - start) / self.vehicle.step_length_m))
        return np.array([self._xy(lane.across, a) for a in np.linspace(start, stop, n + 1)])

    def _nearest_entry(self, remaining: list[int]) -> tuple[int, bool, int]:
        """The unvisited cell whose entry corner is nearest: (index, reversed, direction)."""
        here = self._here()[:2]
        best = None
        for index in remaining:
            cell = self.cells[index]
            for reverse, lane in ((False, cell[0]), (True, cell[-1])):
                for direction, along in ((1, lane.lo), (-1, lane.hi)):
                    d = math.dist(self._xy(lane.across, along), here)
                    if best is None or d < best[0]:
                        best = (d, index, reverse, direction)
        return best[1], best[2], best[3]

    def _here(self) -> tuple[float, float, float]:
        if self._lane is None:
            return self._pose
        lane, direction, _ = self._lane
        return (*self._xy(lane.across, lane.hi if direction > 0 else lane.lo), 0.0)

    # --- transits ----------------------------------------------------------------------------
    def _seeds(self, lane_state=None) -> list[tuple[float, float, float, float]]:
        """Where a transit may start: the pose, or any point of the lane being flown (leaving
        it early costs two per metre left unflown)."""
        state = self._lane if lane_state is None else lane_state
        if state is None:
            return [(*self._pose, 0.0)]
        lane, direction, joined = state
        step = self.vehicle.step_length_m
        end = lane.hi if direction > 0 else lane.lo
        seeds, k = [], 0
        while k == 0 or direction * (end - direction * k * step - joined) >= 0:
            along = end - direction * k * step
            seeds.append(
                (*self._xy(lane.across, along), self._lane_heading(direction), 2.0 * k * step)
            )
            k += 1
        return seeds

    def _find(self, seeds, goal, accept, first: bool, max_expansions: int):
        levels = (self.config.clearance_m, 0.5 * self.config.clearance_m) if first else None
        for clearance in levels or (self.config.clearance_m,):
            found = lattice_transit(
                self.clearance,
                seeds,
                goal,
                accept,
                self.vehicle,
                heading_base=self.heading_base,
                clearance_m=clearance,
                escape=first,
                max_expansions=max_expansions,
            )
            if found is not None:
                return found
        return None

    def _search(self, goal: tuple[float, float], accept) -> tuple[np.ndarray, float] | None:
        """Plan a transit from the current lane or pose; on success append the flown part of
        the lane and the transit to the plan."""
        first = len(self._points) == 1 and self._lane is None
        seeds = self._seeds()
        found = self._find(seeds, goal, accept, first, self.config.max_expansions)
        if found is None:
            return None
        path, seed, heading = found
        if self._lane is not None:
            lane, direction, joined = self._lane
            end = lane.hi if direction > 0 else lane.lo
            leave = end - direction * seed * self.vehicle.step_length_m
            self._append_lane(lane, direction, joined, leave)
            self._lane = None
        seed_heading = seeds[seed][2]
        turns = np.arctan2(np.diff(path[:, 1]), np.diff(path[:, 0]))
        self._points.append(path)
        self._headings.append(np.r_[seed_heading, turns])
        self._pose = (float(path[-1, 0]), float(path[-1, 1]), heading)
        return path, heading

    def _join_lane(self, lane: Lane, direction: int, need_exit: bool = True) -> int | None:
        """Transit onto ``lane`` flown in ``direction`` (each metre of it missed costs two),
        unless (with ``need_exit``) the lane is a dead end: one the vehicle cannot turn round
        from."""
        entry = lane.lo if direction > 0 else lane.hi
        half = 0.5 * (lane.hi - lane.lo)
        heading = self._lane_heading(direction)
        tol = 2.1 * self.delta

        def accept(x: float, y: float, h: float) -> float | None:
            along, across = (x, y) if self.along_x else (y, x)
            ahead = direction * (along - entry)
            ok = (
                abs(across - lane.across) <= 0.6
                and -0.5 <= ahead <= half
                and abs((h - heading + math.pi) % (2 * math.pi) - math.pi) <= tol
            )
            return 2.0 * max(ahead, 0.0) if ok else None

        def turned_round(x: float, y: float, h: float) -> float | None:
            return 0.0 if abs((h - heading) % (2 * math.pi) - math.pi) <= math.pi / 3 else None

        undo = (len(self._points), self._lane, self._pose)
        if self._search(self._xy(lane.across, entry), accept) is None:
            return None
        x, y = self._pose[:2]
        along = (x if self.along_x else y) + direction * self.vehicle.step_length_m
        state = (lane, direction, float(np.clip(along, lane.lo, lane.hi)))
        end = self._xy(lane.across, lane.hi if direction > 0 else lane.lo)
        if need_exit and not self._find(
            self._seeds(state), end, turned_round, False, ESCAPE_EXPANSIONS
        ):
            del self._points[undo[0] :], self._headings[undo[0] :]
            self._lane, self._pose = undo[1], undo[2]
            return None
        self._lane = state
        return direction

    def _append_lane(self, lane: Lane, direction: int, start: float, stop: float) -> None:
        points = self._lane_points(lane, direction, start, stop)
        self._points.append(points)
        self._headings.append(np.full(len(points), self._lane_heading(direction)))

    def _finish_lane(self) -> None:
        if self._lane is None:
            return
        lane, direction, joined = self._lane
        end = lane.hi if direction > 0 else lane.lo
        self._append_lane(lane, direction, joined, end)
        self._pose = (*self._xy(lane.across, end), self._lane_heading(direction))
        self._lane = None

    # --- holes -------------------------------------------------------------------------------
    def _fill_holes(self) -> None:
        """While the plan would see less than ``coverage_target`` of the free seabed, visit the
        unseen patches, nearest first: each gets a transit to a pose that sees its most central
        cell (patches no transit reaches are given up)."""
        cfg, prior = self.config, self.prior
        seen = MetricsAccumulator(prior, self.camera, cfg.usable_range_m)
        self._look(seen, self._points, self._headings)
        if self._lane is not None:  # the lane being flown is seen up to its end
            lane, direction, joined = self._lane
            end = lane.hi if direction > 0 else lane.lo
            points = self._lane_points(lane, direction, joined, end)
            self._look(seen, [points], [np.full(len(points), self._lane_heading(direction))])
        free = prior.classes != OBSTACLE
        given_up = np.zeros_like(free)
        xs, ys = prior.cell_centres()
        min_cells = cfg.min_hole_m2 / prior.resolution_m**2
        n_free = max(int(free.sum()), 1)
        while self.repairs + self.failed_repairs < cfg.max_repairs:
            self.predicted_coverage = float((seen.seen & free).sum() / n_free)
            if self.predicted_coverage >= cfg.coverage_target:
                return
            labels, n = ndimage.label(free & ~seen.seen & ~given_up, structure=np.ones((3, 3)))
            if n == 0:
                return
            sizes = np.bincount(labels.ravel())[1:]
            big = np.flatnonzero(sizes >= min_cells) + 1
            if not len(big):
                return
            here = np.array(self._pose[:2])
            targets = []
            for label in big:
                rows, cols = np.nonzero(labels == label)
                cx, cy = xs[cols].mean(), ys[rows].mean()
                i = int(np.argmin((xs[cols] - cx) ** 2 + (ys[rows] - cy) ** 2))
                targets.append(
                    (math.dist(here, (xs[cols[i]], ys[rows[i]])), rows[i], cols[i], label)
                )
            _, row, col, label = min(targets)
            before = len(self._points)
            if self._search((xs[col], ys[row]), self._sees(xs[col], ys[row])) is None:
                given_up |= labels == label
                self.failed_repairs += 1
                continue
            self.repairs += 1
            self._look(seen, self._points[before:], self._headings[before:])
            if not seen.seen[row, col]:  # seen only at a heading off the lattice's: move on
                given_up |= labels == label

    def _sees(self, tx: float, ty: float):
        """Goal test: the camera at survey altitude sees the point (tx, ty) on the seabed."""
        prior, cam, rng = self.prior, self.camera, self.config.usable_range_m
        tz = float(prior.surface_height(tx, ty))

        def accept(x: float, y: float, h: float) -> float | None:
            z = float(prior.surface_height(x, y)) + self.altitude
            ok = in_view(
                np.float64(tx - x), np.float64(ty - y), np.float64(tz - z), h, 0.0, cam, rng
            )
            return 0.0 if ok else None

        return accept

    def _look(self, seen: MetricsAccumulator, points: list, headings: list) -> None:
        """Mark what the camera would see flying ``points`` level at survey altitude."""
        if not points:
            return
        xy, heading = np.vstack(points), np.concatenate(headings)
        ground = self.prior.surface_height(xy[:, 0], xy[:, 1])
        for (x, y), h, g in zip(xy, heading, ground, strict=True):
            seen.look(Pose(float(x), float(y), float(g) + self.altitude, float(h), 0.0))


class BCDController(WaypointFollower):
    """Flies the BCD lawnmower plan (see the module docstring) and is done at its end."""

    name = "bcd"

    def __init__(self, config: BCDConfig | None = None, camera: CameraConfig | None = None) -> None:
        self.bcd = config or BCDConfig()
        super().__init__(config=self.bcd.follower)
        self.planner = BCDPlanner(self.bcd, camera)

    def plan(self, prior: SiteMap, start: Pose, rng: np.random.Generator) -> np.ndarray:
        return self.planner.plan(prior, start, self.vehicle, rng)
