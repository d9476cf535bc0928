"""A survey memory without localization: what has been imaged, in a dead-reckoned frame.

The paper's policy has no memory, so it flies the same reef again and never covers the rest.
This memory gives it one from what the vehicle already has — never a DVL, USBL, GPS or the
simulator's true pose:

* **Dead reckoning.** The vehicle's own commands and the attitude the autopilot reports
  (ArduSub's ATTITUDE: compass heading, pitch). Each control period the position moves along
  the heading by the distance the commanded surge gives at the nominal cruise speed
  (``step_m`` a period), ramped at the nominal surge acceleration as the vehicle model ramps it
  (a stop still coasts while braking, a restart is slow to gain speed), × cos(pitch).
  Without ATTITUDE the heading and pitch are the commanded ones, integrated from the action
  classes. Currents, speed errors and heading errors are not seen, so the frame drifts; the
  memory degrades with the drift rather than breaking.
* **Seabed points.** Every IR pixel with a return becomes a point (ray × predicted z-depth),
  rotated by the heading, the pitch and the camera's tilt; its horizontal position in the
  dead-reckoned frame falls in a cell of a fixed grid (``cell_m``) around the start.
* **Seen = imaged earlier, not just now.** Each cell keeps the period it was first imaged (a
  point within the usable range fell in it). A forward camera sees the same patch for several
  periods as it approaches (a point enters the view at the range limit and leaves it at the
  footprint's near edge, 6–8 m later at the default camera 3–5 m up), so a cell counts
  as *seen* only once it was first imaged at least ``recent_periods`` periods ago: a first pass
  never greys out what lies ahead, and the policy may follow a reef it imaged a little earlier
  (it stays over OOI doing so); a later return to an imaged patch is greyed.
* **A second pass when nothing new is found.** After more than ``resurvey_after`` frames in a
  row with no new OOI (0: never) nothing is greyed until new OOI shows: the search still steers
  toward a frontier whenever it has a clear turn, and when it has none (a frontier behind an
  obstacle, the whole reef imaged) the policy follows the reef it has imaged instead of
  wandering over sand it sees as empty.

* **Search by frontier.** When more than ``search_patience`` frames in a row show no new OOI
  (fewer than ``min_new_ooi_px`` pixels each), the policy alone would go on searching on the
  spot (its expert sweeps in a circle), flying over what it has imaged already. Until then the
  policy keeps the helm: its own search finds the reef beside it more often than a far frontier
  is worth the sand crossed to it. :meth:`SurveyMemory.search` then steers toward the nearest
  *frontier* — a cell where OOI was imaged next to seabed never imaged, where the reef may go
  on — weighing distance, the turn and (``home_weight``) the distance from the start. With no
  such frontier within ``search_radius_m`` (no reef seen yet, or every reef edge imaged), it
  flies an *expanding spiral* about the start (the search-and-rescue pattern: an Archimedean
  spiral whose rings lie ``spiral_spacing_m`` apart, about one swath of the camera), taken up at
  the radius the vehicle is at, so the imaged area grows outward from where the survey began
  instead of running off in one direction. With an obstacle in the corridor ``clear_m`` ahead
  (avoiding it is the policy's and the safety layer's job), the policy's action stands — unless
  the imaged area has not grown for ``stall_periods`` (the policy circling an obstacle it never
  leaves). The turn it takes is the one nearest the frontier's bearing whose next ``clear_m``
  keep ``OBSTACLE_MARGIN_M`` from every cell where an obstacle was imaged; with none, the
  policy's. When stalled it forgives the obstacles remembered within ``OBSTACLE_MARGIN_M`` of the
  track already flown (the water was crossed; a depth net smears an obstacle's edges into the
  water before it) and, with no turn clear, takes the one with the longest clear run. Pitch
  stays the policy's.
* **A planned survey area** (``survey_box_m``: what BCD is given too, never the OOI) replaces
  the spiral: with no frontier left the search heads for the cheapest never-imaged cell of the
  area (with all of it imaged, back into it when outside). OOI outside the box still counts:
  the box drifts with the dead reckoning, the reef in view does not. The box lies in the
  compass frame, so a run that misses ATTITUDE drops it.

:meth:`SurveyMemory.observe` returns, for one frame, the OOI pixels whose seabed point is seen.
The Navigator draws those as background in the IR (see :func:`uivnav.perception.ir.segdepth`
``seen``), so the policy is drawn to new OOI only. docs/design.md states the contract.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from uivnav.actions import Action, ActionTable
from uivnav.errors import UivnavError, require_positive
from uivnav.sensors import Attitude
from uivnav.sim.camera import CameraConfig, camera_to_world
from uivnav.sim.vehicle import VehicleConfig, surge_profile

log = logging.getLogger(__name__)

OOI_ID, OBSTACLE_ID = 1, 2
CRUISE_MPS = 0.5  # the BlueROV2's survey speed (the simulator's default): step_m = this × period
OBSTACLE_MARGIN_M = 2.0  # the search never heads within this of a remembered obstacle
OBSTACLE_RISE_M = 1.0  # a point this far above the seabed is an obstacle (reef relief is less)


@dataclass(frozen=True)
class MemoryConfig:
    """The memory's geometry. ``step_m``: ground distance of one control period at cruise
    (speed × period); ``period_s``, ``surge_accel_mps2`` and ``max_yaw_rate_dps``: the nominal
    vehicle the dead reckoning models (the simulator's BlueROV2 defaults); ``extent_m``: side of
    the square grid around the start (points beyond it are never remembered); ``survey_box_m``:
    the planned survey area as its west, south, east and north edges in metres east and north of
    the launch point (the frame ATTITUDE's compass heading gives; None: no area given)."""

    cell_m: float = 0.5
    recent_periods: int = 30
    usable_range_m: float = 10.0
    step_m: float = 1.0
    period_s: float = 2.0
    surge_accel_mps2: float = 0.25
    max_yaw_rate_dps: float = 30.0
    max_pitch_deg: float = 30.0
    extent_m: float = 400.0
    min_new_ooi_px: int = 20
    search_patience: int = 10
    resurvey_after: int = 20
    search_radius_m: float = 40.0
    turn_cost_m_per_rad: float = 4.0
    home_weight: float = 0.5
    spiral_spacing_m: float = 8.0
    stall_periods: int = 15
    clear_m: float = 8.0
    survey_box_m: tuple[float, float, float, float] | None = None

    @classmethod
    def for_vehicle(cls, vehicle: VehicleConfig, **changes) -> MemoryConfig:
        """The memory of a vehicle: its cruise step, period, surge and turn limits."""
        return cls(
            step_m=vehicle.step_length_m,
            period_s=vehicle.period_s,
            surge_accel_mps2=vehicle.surge_accel_mps2,
            max_yaw_rate_dps=vehicle.max_yaw_rate_dps,
            max_pitch_deg=vehicle.max_pitch_deg,
            **changes,
        )

    def __post_init__(self) -> None:
        for name, lo in (
            ("recent_periods", 1),
            ("stall_periods", 1),
            ("search_patience", 0),
            ("resurvey_after", 0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and lo <= value <= 1000):
                raise UivnavError(f"memory {name} must be an integer in {lo}..1000, got {value!r}")
        if not (isinstance(self.min_new_ooi_px, int) and self.min_new_ooi_px >= 0):
            raise UivnavError(f"memory min_new_ooi_px must be ≥ 0, got {self.min_new_ooi_px!r}")
        for name in (
            "cell_m",
            "usable_range_m",
            "step_m",
            "period_s",
            "surge_accel_mps2",
            "max_yaw_rate_dps",
            "extent_m",
            "search_radius_m",
            "spiral_spacing_m",
            "clear_m",
        ):
            require_positive(getattr(self, name), f"memory {name}")
        for name in ("turn_cost_m_per_rad", "home_weight"):
            value = getattr(self, name)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value >= 0):
                raise UivnavError(f"memory {name} must be a finite number ≥ 0, got {value!r}")
        if not 0 <= self.max_pitch_deg <= 80:
            raise UivnavError(f"memory max_pitch_deg must be in [0, 80], got {self.max_pitch_deg}")
        if self.survey_box_m is not None:
            box = self.survey_box_m
            half = 0.5 * self.extent_m
            if not (
                len(box) == 4
                and all(isinstance(v, (int, float)) and math.isfinite(v) for v in box)
                and -half <= box[0] < box[2] <= half
                and -half <= box[1] < box[3] <= half
            ):
                raise UivnavError(
                    "memory survey_box_m must be WEST SOUTH EAST NORTH in metres from the launch "
                    f"point, west < east, south < north, within ±{half:g} m, got {box!r}"
                )
        if self.extent_m / self.cell_m > 8192:
            raise UivnavError(
                f"memory grid of {self.extent_m:g} m at {self.cell_m:g} m cells is too large"
            )


def _wrap(angle):
    """Angle(s) wrapped into [-π, π)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


class DeadReckoning:
    """Position (m) in the frame of the run's start, from commands and attitude alone."""

    def __init__(self, config: MemoryConfig, actions: ActionTable) -> None:
        self.config, self.actions = config, actions
        self.max_pitch = math.radians(config.max_pitch_deg)
        self.max_turn = math.radians(config.max_yaw_rate_dps) * config.period_s
        self.reset()

    def reset(self) -> None:
        self.x = self.y = 0.0
        self.heading = self.pitch = 0.0
        self.speed = 1.0  # surge as a fraction of cruise (a run starts at cruise, as the sim's)
        self._commanded: Action | None = None
        self._started = False

    def command(self, action: Action) -> None:
        """The action sent for the coming period."""
        self._commanded = action

    def update(self, attitude: Attitude | None) -> None:
        """Advance over the period just flown (at the frame that starts the next one)."""
        action = self._commanded
        if action is not None:
            turn = self.actions.yaw_change_rad(action.yaw_class)
            heading = self.heading + min(max(turn, -self.max_turn), self.max_turn)
            pitch = self.pitch + self.actions.pitch_change_rad(action.pitch_class)
            pitch = min(max(pitch, -self.max_pitch), self.max_pitch)
        else:
            heading, pitch = self.heading, self.pitch
        if attitude is not None:
            heading, pitch = float(attitude.heading), float(attitude.pitch)
        if action is not None and self._started:
            cfg = self.config
            # in units of cruise speed and one period, the ramp of the vehicle model's surge
            ramp = cfg.surge_accel_mps2 * cfg.period_s**2 / cfg.step_m
            share, self.speed = surge_profile(self.speed, float(action.surge), 1.0, ramp)
            run = cfg.step_m * share * math.cos(pitch)
            self.x += run * math.cos(heading)
            self.y += run * math.sin(heading)
        self.heading, self.pitch = heading % (2 * math.pi), pitch
        self._started = True


class SurveyMemory:
    """The seabed imaged so far, in the dead-reckoned frame (see the module docstring)."""

    def __init__(
        self,
        config: MemoryConfig | None = None,
        camera: CameraConfig | None = None,
        actions: ActionTable | None = None,
    ) -> None:
        self.config = config or MemoryConfig()
        self.camera = camera or CameraConfig()
        self.dr = DeadReckoning(self.config, actions or ActionTable())
        n = int(math.ceil(self.config.extent_m / self.config.cell_m))
        self._first = np.full((n, n), -1, np.int32)  # period first imaged; -1 never
        self._ooi = np.zeros((n, n), bool)  # OOI imaged in the cell
        self._obst = np.zeros((n, n), bool)  # an obstacle imaged in the cell
        self._flown = np.zeros((n, n), bool)  # within OBSTACLE_MARGIN_M of the track flown
        self._area = None if self.config.survey_box_m is None else self._box_cells(n)
        self._rays: dict[tuple[int, int], np.ndarray] = {}
        self.reset()

    def reset(self) -> None:
        """Forget everything (the start of a run, or after a failsafe: the frame is lost)."""
        self._first[:] = -1
        self._ooi[:] = False
        self._obst[:] = False
        self._flown[:] = False
        self.new_ooi_px: int | None = None  # new OOI pixels of the frame just observed
        self.nothing_new = 0  # frames in a row, up to the last observed, with no new OOI
        self.obstacle_near = False  # an obstacle within clear_m in the frame just observed
        self._last_new_cells = 0  # the period the imaged area last grew by a square metre
        self.searching = 0  # periods steered by the frontier search
        # the spiral search: its sense (+1 counter-clockwise), radius (m), the bearing from the
        # start at the last spiral period, and that period (-1: not spiralling)
        self._spiral_sense, self._spiral_r, self._spiral_b, self._spiral_at = 1.0, 0.0, 0.0, -1
        self.dr.reset()
        self.frames = 0  # frames observed
        self.periods = 0  # control periods dead-reckoned (frames and unusable frames)
        self.attitude_missing = 0
        self._warned = False

    def _box_cells(self, n: int) -> tuple[slice, slice]:
        """The rows and columns of the grid whose cell centres lie in the survey box."""
        west, south, east, north = self.config.survey_box_m
        centre = (np.arange(n) + 0.5) * self.config.cell_m - 0.5 * n * self.config.cell_m

        def span(low: float, high: float) -> slice:
            inside = np.flatnonzero((centre >= low) & (centre <= high))
            return slice(int(inside[0]), int(inside[-1]) + 1)

        return span(south, north), span(west, east)

    @property
    def area(self) -> tuple[slice, slice] | None:
        """The survey area's rows and columns of the grid, or None: none given, or the heading is
        no compass one (a period without ATTITUDE: the frame is then the start's heading, not east
        and north)."""
        return self._area if self.attitude_missing == 0 else None

    @property
    def imaged_cells(self) -> int:
        return int((self._first >= 0).sum())

    def grid(self) -> np.ndarray:
        """The imaged cells, bool (row 0 at the grid's south edge, the start at the centre)."""
        return self._first >= 0

    def command(self, action: Action) -> None:
        """Tell the memory the action sent for the coming period (its dead reckoning needs it)."""
        self.dr.command(action)
        self.new_ooi_px = None

    def search(self, action: Action) -> Action:
        """The policy's ``action``, or a turn toward the nearest frontier when more than
        ``search_patience`` frames in a row, up to the one just observed, showed no new OOI (see
        the module docstring)."""
        if self.new_ooi_px is None or self.nothing_new <= self.config.search_patience:
            return action
        # the policy was taught to avoid obstacles: leave it the helm, unless the imaged area has
        # not grown for stall_periods (it is circling an obstacle it will never leave)
        stalled = self.periods - self._last_new_cells >= self.config.stall_periods
        if self.obstacle_near and not stalled:
            return action
        bearing = self._frontier_bearing()
        if bearing is None:
            return action
        step = math.radians(self.dr.actions.yaw_delta_deg)
        want = max(-3, min(3, round(bearing / step)))
        turns = sorted(range(-3, 4), key=lambda t: (abs(t - want), -t * want))
        # stalled: the obstacles remembered where the vehicle has flown were spurious
        obst = self._obst & ~self._flown if stalled else self._obst
        free = [self._free_m(self.dr.heading + turn * step, obst) for turn in turns]
        if max(free) >= self.config.clear_m:  # the turn nearest the frontier that is clear
            turn = turns[free.index(next(f for f in free if f >= self.config.clear_m))]
        elif stalled and max(free) > 0:  # boxed in by remembered obstacles: the freest turn
            turn = turns[free.index(max(free))]
        else:
            return action
        self.searching += 1
        return replace(action, yaw_class=3 + turn)

    def _free_m(self, heading: float, obst: np.ndarray) -> float:
        """How far along ``heading`` (up to ``clear_m``) the path keeps ``OBSTACLE_MARGIN_M``
        from every obstacle cell of ``obst``."""
        cell = self.config.cell_m
        n = obst.shape[0]
        half = 0.5 * n * cell
        margin = int(math.ceil(OBSTACLE_MARGIN_M / cell))
        for d in np.arange(cell, self.config.clear_m + 1e-9, cell):
            c = int((self.dr.x + d * math.cos(heading) + half) / cell)
            r = int((self.dr.y + d * math.sin(heading) + half) / cell)
            r0, r1 = max(r - margin, 0), min(r + margin + 1, n)
            c0, c1 = max(c - margin, 0), min(c + margin + 1, n)
            if r0 < r1 and c0 < c1 and obst[r0:r1, c0:c1].any():
                return float(d - cell)
        return self.config.clear_m

    def _frontier_bearing(self) -> float | None:
        """Heading change (rad, CCW) toward the cheapest frontier cell, or None."""
        cfg = self.config
        n, cell = self._first.shape[0], cfg.cell_m
        half = 0.5 * n * cell
        cx, cy = (self.dr.x + half) / cell, (self.dr.y + half) / cell
        r = int(cfg.search_radius_m / cell)
        c0, c1 = max(1, int(cx) - r), min(n - 1, int(cx) + r + 1)
        r0, r1 = max(1, int(cy) - r), min(n - 1, int(cy) + r + 1)
        if c0 >= c1 or r0 >= r1:
            return None
        never = self._first[r0 - 1 : r1 + 1, c0 - 1 : c1 + 1] < 0
        open_side = never[:-2, 1:-1] | never[2:, 1:-1] | never[1:-1, :-2] | never[1:-1, 2:]
        rows, cols = np.nonzero(self._ooi[r0:r1, c0:c1] & open_side)
        x = (cols + c0 + 0.5) * cell - half
        y = (rows + r0 + 0.5) * cell - half
        dx, dy = x - self.dr.x, y - self.dr.y
        dist = np.hypot(dx, dy)
        turn = _wrap(np.arctan2(dy, dx) - self.dr.heading)
        ok = (dist >= 3.0) & (dist <= cfg.search_radius_m)
        if not ok.any():
            area = self.area
            return self._spiral_turn() if area is None else self._unimaged_turn(area)
        # near first, turning little, and growing the imaged area outward from the start
        cost = dist + cfg.turn_cost_m_per_rad * np.abs(turn) + cfg.home_weight * np.hypot(x, y)
        return float(turn[np.flatnonzero(ok)[np.argmin(cost[ok])]])

    def _unimaged_turn(self, area: tuple[slice, slice]) -> float | None:
        """Heading change toward the cheapest never-imaged cell of the survey area (near and
        ahead first) that keeps ``OBSTACLE_MARGIN_M`` from the obstacles remembered and from the
        track flown (seabed the vehicle passed over lies under or behind a forward camera: a
        target there is circled, never imaged). With the whole area imaged: back toward its
        centre when outside it, else None (the policy's)."""
        cfg = self.config
        n, cell = self._first.shape[0], cfg.cell_m
        margin = int(math.ceil(OBSTACLE_MARGIN_M / cell))
        rs, cs = area
        # the box's window only, its obstacles dilated from those up to a margin beyond it
        r0, c0 = max(rs.start - margin, 0), max(cs.start - margin, 0)
        grown = ndimage.binary_dilation(
            self._obst[r0 : rs.stop + margin, c0 : cs.stop + margin], iterations=margin
        )
        near_obstacle = grown[rs.start - r0 : rs.stop - r0, cs.start - c0 : cs.stop - c0]
        target = (self._first[area] < 0) & ~near_obstacle & ~self._flown[area]
        rows, cols = np.nonzero(target)
        half = 0.5 * n * cell
        dx = (cols + cs.start + 0.5) * cell - half - self.dr.x
        dy = (rows + rs.start + 0.5) * cell - half - self.dr.y
        dist = np.hypot(dx, dy)
        ok = dist >= cfg.clear_m  # nearer, a turn toward it orbits it out of view
        if not ok.any():
            west, south, east, north = cfg.survey_box_m
            x, y = self.dr.x, self.dr.y
            if west <= x <= east and south <= y <= north:
                return None
            aim = math.atan2(0.5 * (south + north) - y, 0.5 * (west + east) - x)
            return float(_wrap(aim - self.dr.heading))
        turn = _wrap(np.arctan2(dy, dx) - self.dr.heading)
        cost = dist + cfg.turn_cost_m_per_rad * np.abs(turn)
        return float(turn[np.flatnonzero(ok)[np.argmin(cost[ok])]])

    def _spiral_turn(self) -> float | None:
        """Heading change onto the expanding spiral about the start (pure pursuit of a point two
        periods ahead on it), taken up at the current radius (at least half a ring's spacing) when
        the spiral (re)starts."""
        x, y = self.dr.x, self.dr.y
        radius = math.hypot(x, y)
        if radius < 1e-6:
            return None
        growth = self.config.spiral_spacing_m / (2 * math.pi)  # radius gained per radian
        bearing = math.atan2(y, x)  # from the start
        if self._spiral_at != self.periods - 1:  # (re)start: the sense that turns least
            self._spiral_r = max(radius, 0.5 * self.config.spiral_spacing_m)
            ccw = abs(_wrap(bearing + math.pi / 2 - self.dr.heading))
            self._spiral_sense = 1.0 if ccw <= math.pi / 2 else -1.0
        else:
            self._spiral_r += growth * max(
                0.0, self._spiral_sense * _wrap(bearing - self._spiral_b)
            )
        self._spiral_b, self._spiral_at = bearing, self.periods
        ahead = 2.0 * self.config.step_m / max(self._spiral_r, self.config.step_m)
        aim_b = bearing + self._spiral_sense * ahead
        aim_r = self._spiral_r + growth * ahead
        aim_x, aim_y = aim_r * math.cos(aim_b), aim_r * math.sin(aim_b)
        return float(_wrap(math.atan2(aim_y - y, aim_x - x) - self.dr.heading))

    def advance(self, attitude: Attitude | None = None) -> None:
        """Dead-reckon over the period just flown (also for a frame that could not be used)."""
        if attitude is not None and not (
            math.isfinite(attitude.heading) and math.isfinite(attitude.pitch)
        ):
            attitude = None
        if attitude is None:
            self.attitude_missing += 1
            if not self._warned:
                log.warning("no ATTITUDE from the vehicle: the memory uses the commanded heading")
                self._warned = True
        x0, y0 = self.dr.x, self.dr.y
        self.dr.update(attitude)
        self._fly_over(x0, y0)
        self.periods += 1

    def _fly_over(self, x0: float, y0: float) -> None:
        """Mark the water within ``OBSTACLE_MARGIN_M`` of the track just flown (from ``x0, y0``
        to now): a stalled search forgives the obstacles remembered there (spurious returns
        that would otherwise box it in where it has flown)."""
        cell, n = self.config.cell_m, self._flown.shape[0]
        half = 0.5 * n * cell
        reach = int(math.ceil(OBSTACLE_MARGIN_M / cell))
        length = math.hypot(self.dr.x - x0, self.dr.y - y0)
        for t in np.linspace(0.0, 1.0, max(2, int(length / cell) + 2)):
            c = int((x0 + t * (self.dr.x - x0) + half) / cell)
            r = int((y0 + t * (self.dr.y - y0) + half) / cell)
            r0, r1 = max(r - reach, 0), min(r + reach + 1, n)
            c0, c1 = max(c - reach, 0), min(c + reach + 1, n)
            if r0 < r1 and c0 < c1:
                self._flown[r0:r1, c0:c1] = True

    def observe(
        self, depth: np.ndarray, seg: np.ndarray, attitude: Attitude | None = None
    ) -> np.ndarray:
        """Advance the dead reckoning to this frame, return the mask of OOI pixels already
        imaged (none on a second pass), then add this frame's near seabed points to the memory."""
        self.advance(attitude)
        col, row, valid, standing, ahead, side = self._cells(np.asarray(depth, np.float32))
        now = self.periods
        first = np.full(depth.shape, -1, np.int32)
        first[valid] = self._first[row[valid], col[valid]]
        seen = (first >= 0) & (first <= now - self.config.recent_periods)
        seg = np.asarray(seg)
        ooi = valid & (seg == OOI_ID)
        # an obstacle is what the seg net calls one or what stands out of the seabed
        obstacle = valid & ((seg == OBSTACLE_ID) | standing)
        corridor = (ahead > 0) & (ahead < self.config.clear_m) & (np.abs(side) < OBSTACLE_MARGIN_M)
        self.obstacle_near = bool((obstacle & corridor).any())
        seen &= ooi
        self.new_ooi_px = int(ooi.sum() - seen.sum())
        new_ooi = self.new_ooi_px >= self.config.min_new_ooi_px
        self.nothing_new = 0 if new_ooi else self.nothing_new + 1
        new = valid & (first < 0)
        if np.unique(row[new] * self._first.shape[1] + col[new]).size * self.config.cell_m**2 >= 1:
            self._last_new_cells = now
        self._first[row[new], col[new]] = now
        self._ooi[row[ooi], col[ooi]] = True
        self._obst[row[obstacle], col[obstacle]] = True
        self.frames += 1
        if self.config.resurvey_after and self.nothing_new > self.config.resurvey_after:
            return np.zeros_like(seen)
        return seen

    def _cells(self, depth: np.ndarray):
        """Per pixel: grid column, row, validity (a return within the usable range), whether its
        point stands more than ``OBSTACLE_RISE_M`` above the seabed (the median height of the
        bottom quarter of the image, which looks at the seabed just ahead), and its distance
        ahead of and to the left of the vehicle."""
        h, w = depth.shape
        rays = self._rays.get((h, w))
        if rays is None:
            cam = CameraConfig(
                width=w,
                height=h,
                hfov_deg=self.camera.hfov_deg,
                vfov_deg=self.camera.vfov_deg,
                tilt_down_deg=self.camera.tilt_down_deg,
            )
            rays = self._rays[(h, w)] = cam.pixel_rays().astype(np.float32)
        rot = camera_to_world(self.dr.heading, self.dr.pitch, self.camera.tilt_down_deg)
        cam_pts = rays * depth[..., None]  # (h, w, 3) camera frame: right, down, forward
        dx = cam_pts @ rot[0].astype(np.float32)
        dy = cam_pts @ rot[1].astype(np.float32)
        dz = cam_pts @ rot[2].astype(np.float32)
        slant = np.sqrt(dx * dx + dy * dy + dz * dz)
        valid = np.isfinite(slant) & (depth > 0) & (slant <= self.config.usable_range_m)
        n = self._first.shape[0]
        half = 0.5 * n * self.config.cell_m
        col = np.floor((self.dr.x + dx + half) / self.config.cell_m)
        row = np.floor((self.dr.y + dy + half) / self.config.cell_m)
        valid &= (col >= 0) & (col < n) & (row >= 0) & (row < n)
        col = np.where(valid, col, 0).astype(np.intp)
        row = np.where(valid, row, 0).astype(np.intp)
        bottom = valid[3 * h // 4 :]
        seabed = float(np.median(dz[3 * h // 4 :][bottom])) if bottom.any() else -np.inf
        standing = valid & (dz > seabed + OBSTACLE_RISE_M)
        ch, sh = math.cos(self.dr.heading), math.sin(self.dr.heading)
        return col, row, valid, standing, dx * ch + dy * sh, dy * ch - dx * sh
