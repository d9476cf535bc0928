"""The safety layer between the policy and the vehicle: never drive into what is ahead.

The Navigator consults a :class:`Shield` at the end of every ``act`` (the benchmark, the MAVLink
loop and the ROS 2 node share it). From the frame's predicted depth (the obstacle depth net's,
when the models have one: docs/perception/README.md) and the forward sonar's range, when the
vehicle has one, it estimates the *clearance* of the corridor the vehicle will sweep in the
next periods: the distance to the nearest obstacle inside a box around the body's path, along
the bearing the policy commands. Then:

* enough clearance for the commanded surge → the policy's action goes through unchanged;
* enough only at a lower surge → the same turn at that surge (slow down);
* not enough even to stop → **take over**: stop (surge 0) and turn in place, at the largest
  yaw class, towards the freest bearing the camera sees, level the pitch, and keep turning the
  same way until the corridor straight ahead is clear by ``clear_m``; then hand back;
* turned a full circle without finding a free bearing → **stop and hold** (:data:`STOP`:
  neutral heading and pitch, zero surge), never drive on; the vehicle holds until the corridor
  ahead clears.

Thresholds follow from the vehicle (docs/safety.md): with cruise speed v, period T and surge
acceleration a, a command issued now is flown for one period before the next can brake, so a
surge s is allowed when ``d(u0 → s·v, T) + u_end² / 2a + margin_m`` fits in the clearance
(:func:`uivnav.sim.vehicle.surge_profile`; u0 the speed the shield's own commands have left):
at the defaults 1.0 m + 0.5 m + 0.5 m = 2.0 m for cruise from cruise. Control is handed back
when ``clear_m`` = that distance plus one cruise period (3.0 m) is free, a hysteresis of one
step so the shield does not chatter. The corridor is the BlueROV2's body (0.58 m wide with its
guards, 0.25 m high, the sim's 0.15 m bottom clearance) with 0.2 m around it; ``margin_m``
(0.5 m) covers the nose ahead of the vehicle's centre (0.23 m) and the depth net's error.
The camera (80°×64°, tilted 30° down) sees the corridor's full width from 0.6 m ahead and its
top up to the horizon, so what the margin does not cover is the sonar's to see.

The camera's points are checked as near as they may be: their horizontal position divided by
``depth_factor`` (1.25), so the thresholds hold while the depth net puts an obstacle up to 25 %
farther than it is, ahead of the vehicle and beside its corridor alike (a wall read 0.6 m to
the side may be 0.48 m off, inside the corridor): the error band of δ<1.25, beyond which a
prediction counts as *too far* (the dangerous error, measured by ``uivnav perception-eval`` on
obstacle pixels by range). Near walls the net errs too far more often than too near
(docs/safety.md), and a margin in metres cannot cover an error that grows with the range. The
points are remembered as near as that, too. The sonar's range is taken as it is.

With the nose up (the attitude's pitch, when known) the vehicle flies along its body axis unless
a depth limit holds it level (the surface, the altitude ceiling): then the body-axis corridor
passes over what stands ahead at the vehicle's own height. So a nose-up vehicle's camera points
are checked in two corridors, along the body axis and level (the points levelled by the pitch),
and the nearer clearance counts. Each corridor's remembered points (below) are carried as that
corridor's motion would carry them: along the body axis, or level.

While the attitude is known, the pitch is kept within the survey's envelope
(``max_pitch_deg``, 10°: the teacher never flies further, and a survey camera pitched further
looks off the seabed), or brought back to level from beyond it; with the sonar in use, within
its half-beam too (15°): the sonar is body-fixed, and a vehicle pitched further flies level
along a depth limit while its beam looks above or below the corridor. Such a pitch correction
counts as an intervention too.

A single beam sees only what is ahead, so the shield remembers the echoes of the last
``echo_memory_periods`` periods (12) as points in the body frame, carried along by its own
commands (the turn, or the attitude's heading change when known, then the period's run): a
wall the sonar swept while the vehicle turned in place stays in the corridor checks of the
bearings the policy turns back to. A fresh reading clears the remembered echoes in the core of
its beam (half its width) nearer than itself less ``ECHO_CLEAR_MARGIN_M``: the beam found
nothing there, so an echo remembered there (the seabed ahead of a vehicle that was nose down,
which as a point in the body frame would otherwise reach the corridor) is gone.

The camera's points in the body's height band within ``CAMERA_MEMORY_M`` are remembered the
same way, for ``camera_memory_periods`` periods: the depth net reads a wall that fills the view
too far (it has no seabed left to judge it by), while the same wall read from a few metres,
periods earlier, was nearly right; carried closer as the vehicle flies on, those points stop it
(docs/safety.md). A wall the vehicle turned along stays in the checks too.

Sonar readings (``sonar_m``): metres, ``inf`` (answered, no target) or None (no reading). NaN,
negative and out-of-range values are ignored and counted (``bad_sonar``). A sonar that gave
readings and then none for ``sonar_timeout_periods`` periods is declared silent: a warning is
logged and the shield goes on with the camera only (``sensors`` says which it uses); until
then a missed reading is replaced by the last one less the distance flown since.

``interventions`` counts the takeovers and slowdowns: each maximal run of consecutive periods
in which the shield changed the policy's command is one.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np

from uivnav.actions import CENTER_CLASS, STOP, Action
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig, camera_to_world
from uivnav.sim.vehicle import VehicleConfig, stopping_run_m, surge_profile

log = logging.getLogger(__name__)

SURGE_LEVELS = (1.0, 0.5)  # cruise, slow; below slow the shield stops and turns in place
BEARINGS_DEG = (-30.0, -15.0, 0.0, 15.0, 30.0)  # candidate corridors inside the camera's view
CAMERA_MEMORY_M = 8.0  # camera points remembered up to this far (past every hand-back distance)
ECHO_CLEAR_MARGIN_M = 0.5  # a fresh sonar reading clears remembered echoes this much nearer


@dataclass(frozen=True)
class ShieldConfig:
    """Corridor size, margins and sonar handling (defaults derived in the module docstring)."""

    half_width_m: float = 0.5
    below_m: float = 0.35
    above_m: float = 0.33
    margin_m: float = 0.5
    depth_factor: float = 1.25  # the camera's points are checked this much nearer
    hysteresis_m: float | None = None  # None: one cruise period (speed × period)
    min_pixels: int = 10
    sonar_min_m: float = 0.3
    sonar_max_m: float = 50.0
    sonar_timeout_periods: int = 3
    sonar_beam_deg: float = 30.0
    max_pitch_deg: float = 10.0  # the survey's pitch envelope (either sign), with the attitude
    echo_memory_periods: int = 12
    camera_memory_periods: int = 8
    camera: CameraConfig = field(default_factory=CameraConfig)

    def __post_init__(self) -> None:
        for name in ("half_width_m", "below_m", "above_m", "margin_m", "sonar_min_m"):
            _check(name, getattr(self, name), 0.0, 10.0)
        if self.hysteresis_m is not None:
            _check("hysteresis_m", self.hysteresis_m, 0.0, 20.0)
        _check("depth_factor", self.depth_factor, 1.0, 4.0)
        _check("sonar_max_m", self.sonar_max_m, self.sonar_min_m + 1e-9, 500.0)
        _check("sonar_beam_deg", self.sonar_beam_deg, 1.0, 90.0)
        _check("max_pitch_deg", self.max_pitch_deg, 0.0, 80.0)
        for name, lo, hi in (
            ("min_pixels", 1, 100000),
            ("sonar_timeout_periods", 1, 1000),
            ("echo_memory_periods", 1, 1000),
            ("camera_memory_periods", 0, 1000),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise UivnavError(f"shield {name} must be an integer in {lo}..{hi}, got {value!r}")


def _levelled(pts: np.ndarray, pitch: float) -> np.ndarray:
    """Body-frame points (x forward, z up) of a vehicle pitched up by ``pitch`` (rad) in the
    levelled frame (x horizontal along the heading, z up); ``-pitch`` takes them back."""
    if pitch == 0.0:
        return pts
    c, s = math.cos(pitch), math.sin(pitch)
    out = pts.copy()
    out[:, 0] = c * pts[:, 0] - s * pts[:, 2]
    out[:, 2] = s * pts[:, 0] + c * pts[:, 2]
    return out


def _check(name: str, value, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and lo <= value <= hi):
        raise UivnavError(f"shield {name} must be a number in [{lo:g}, {hi:g}], got {value!r}")


class Shield:
    """The safety layer; ``filter(action, depth=, sonar_m=, pitch=)`` once a control period."""

    def __init__(self, config: ShieldConfig | None = None, vehicle: VehicleConfig | None = None):
        self.config = config or ShieldConfig()
        self._rays: dict[tuple[int, int], np.ndarray] = {}
        self.reset(vehicle)

    @classmethod
    def for_period(cls, config: ShieldConfig, period_s: float, speed_mps: float) -> Shield:
        """A shield whose dead reckoning steps ``period_s`` at ``speed_mps`` a control period
        (deploy's rate, not the simulator's 2 s)."""
        return cls(config, vehicle=VehicleConfig(speed_mps=speed_mps, period_s=period_s))

    def reset(self, vehicle: VehicleConfig | None = None) -> None:
        """Start a run (at cruise speed, handing control to the policy)."""
        if vehicle is not None or not hasattr(self, "vehicle"):
            self.vehicle = vehicle or VehicleConfig()
        v = self.vehicle
        self.hysteresis_m = (
            v.step_length_m if self.config.hysteresis_m is None else self.config.hysteresis_m
        )
        self.clear_m = self.required_m(v.speed_mps, 1.0) + self.hysteresis_m
        self.speed = v.speed_mps
        self.state = "pass"  # pass | turn | hold
        self.turn_sign = 1
        self.turned = 0.0
        self.interventions = 0
        self.bad_sonar = 0
        self.last_clearance: float | None = None
        self._altered = False
        self._sonar_seen = False
        self._sonar_missing = 0
        self._sonar_last = math.inf
        self._sonar_fresh = False
        self._run = 0.0  # distance the shield's last command flew (its own estimate)
        self._pending: tuple[float, float | None] = (0.0, None)  # last turn, heading then
        self._echoes = np.zeros((0, 3))  # remembered echoes: body x, y (m), age (periods)
        # remembered camera points (x, y, z, age) of the body-axis and the level corridor
        self._camera_pts = {frame: np.zeros((0, 4), np.float32) for frame in ("body", "level")}
        self.sonar_silent = False

    # --- thresholds -----------------------------------------------------------------------
    def required_m(self, u0: float, surge: float) -> float:
        """Clearance a command of ``surge`` needs from speed ``u0``: this period's run, the
        braking distance after it and the margin."""
        v = self.vehicle
        run = stopping_run_m(u0, surge * v.speed_mps, v.period_s, v.surge_accel_mps2)
        return run + self.config.margin_m

    @property
    def sensors(self) -> str:
        """What the shield uses now: ``camera+sonar`` or ``camera``."""
        return "camera+sonar" if self._sonar_seen and not self.sonar_silent else "camera"

    # --- perception of the corridor -----------------------------------------------------
    def points(self, depth: np.ndarray) -> np.ndarray:
        """Body-frame points (x forward, y left, z up; N×3) of the finite, positive depths."""
        h, w = depth.shape
        rays = self._rays.get((h, w))
        if rays is None:
            c = self.config.camera
            cam = CameraConfig(w, h, c.hfov_deg, c.vfov_deg, c.tilt_down_deg, c.max_range_m)
            rot = camera_to_world(0.0, 0.0, cam.tilt_down_deg)
            rays = (cam.pixel_rays().reshape(-1, 3).astype(np.float64) @ rot.T).astype(np.float32)
            self._rays[(h, w)] = rays
        d = np.asarray(depth, np.float32).reshape(-1)
        ok = np.isfinite(d) & (d > 0)
        return rays[ok] * d[ok, None]

    def clearance(self, pts: np.ndarray, bearing: float) -> float:
        """Distance to the obstacle nearest in the corridor along ``bearing`` (rad, CCW from
        the body axis): the ``min_pixels``-th nearest point in the box (inf when fewer)."""
        cfg = self.config
        if pts is None or not len(pts):
            return math.inf
        cb, sb = math.cos(bearing), math.sin(bearing)
        x = pts[:, 0] * cb + pts[:, 1] * sb
        y = -pts[:, 0] * sb + pts[:, 1] * cb
        z = pts[:, 2]
        box = (x > 0) & (np.abs(y) <= cfg.half_width_m) & (z >= -cfg.below_m) & (z <= cfg.above_m)
        near = x[box]
        if near.size < cfg.min_pixels:
            return math.inf
        return float(np.partition(near, cfg.min_pixels - 1)[cfg.min_pixels - 1])

    def _sonar(self, sonar_m) -> float:
        """The sonar's range for this period (inf when it gives none); tracks silence."""
        cfg = self.config
        valid = None
        self._sonar_fresh = False
        if sonar_m is not None:
            try:
                r = float(sonar_m)
            except (TypeError, ValueError):
                r = math.nan
            if r == math.inf or cfg.sonar_min_m <= r <= cfg.sonar_max_m:
                valid = r
            else:
                self.bad_sonar += 1
                if self.bad_sonar % 100 == 1:
                    log.warning(
                        "shield ignores sonar reading %r (bad reading %d)", sonar_m, self.bad_sonar
                    )
        if valid is not None:
            if self.sonar_silent:
                log.warning("shield: the sonar answers again; using camera+sonar")
            self._sonar_seen, self._sonar_missing, self.sonar_silent = True, 0, False
            self._sonar_last, self._sonar_fresh = valid, True
            return valid
        if self._sonar_seen and not self.sonar_silent:
            self._sonar_missing += 1
            # a missed reading: the last one, less the distance flown since (dead reckoning)
            self._sonar_last -= self._run
            if self._sonar_missing >= cfg.sonar_timeout_periods:
                self.sonar_silent = True
                log.warning(
                    "shield: no sonar reading for %d periods; going on with the camera only",
                    self._sonar_missing,
                )
            else:
                return max(self._sonar_last, 0.0)
        return math.inf

    # --- the filter -----------------------------------------------------------------------
    def filter(
        self,
        action: Action,
        *,
        depth: np.ndarray | None = None,
        sonar_m=None,
        pitch=None,
        heading=None,
    ) -> Action:
        """The command to fly instead of ``action`` (often ``action`` itself). ``pitch`` and
        ``heading`` (rad) are the autopilot's attitude, when known."""
        policy_action = action
        cfg, table = self.config, self.vehicle.actions
        self._move_remembered(heading)
        nose = 0.0 if pitch is None else float(pitch)
        seen = None if depth is None else self.points(depth)
        corridors = [self._recall("body", seen)]  # along the body axis, and level when nose up
        if nose > 0:
            corridors.append(self._recall("level", None if seen is None else _levelled(seen, nose)))
        corridors = [pts for pts in corridors if pts is not None]
        sonar = self._sonar(sonar_m)
        half_beam = math.radians(cfg.sonar_beam_deg) / 2.0
        if self._sonar_fresh:
            self._clear_echoes(sonar, half_beam / 2.0)
            if math.isfinite(sonar):  # a new echo: remember it
                self._echoes = np.vstack([self._echoes, [[sonar, 0.0, 0.0]]])

        def ahead(bearing: float) -> float:
            cam = min((self.clearance(pts, bearing) for pts in corridors), default=math.inf)
            room = min(cam, self._echo_clearance(bearing))
            return min(room, sonar) if abs(bearing) <= half_beam + 1e-9 else room

        if pitch is not None:
            action = self._pitch_envelope(action, float(pitch))
        out = None
        if self.state == "pass":
            bearing = table.yaw_change_rad(action.yaw_class)
            room = ahead(bearing)
            self.last_clearance = room
            out = self._allowed(action, room)
            if out is None:
                self.state, self.turned = "turn", 0.0
                free = {b: ahead(math.radians(b)) for b in BEARINGS_DEG}
                best = max(free.values())
                sides = [b for b, c in free.items() if c == best and b != 0]
                if sides and best > room:
                    self.turn_sign = 1 if sides[0] > 0 else -1
                else:  # no side freer: turn the way the policy wanted, else left
                    self.turn_sign = -1 if bearing < 0 else 1
        if self.state in ("turn", "hold"):
            room = ahead(0.0)
            self.last_clearance = room
            if room >= self.clear_m:  # hand back: the policy's turn if its corridor is free
                self.state = "pass"
                bearing = table.yaw_change_rad(action.yaw_class)
                out = self._allowed(action, ahead(bearing))
                if out is None:
                    straight = Action(CENTER_CLASS, action.pitch_class, action.surge)
                    out = self._allowed(straight, room) or straight
            elif self.state == "turn" and self.turned < 2 * math.pi - 1e-9:
                yaw = table.yaw_class_for(self.turn_sign * 3 * math.radians(table.yaw_delta_deg))
                self.turned += abs(table.yaw_change_rad(yaw))
                level = CENTER_CLASS if pitch is None else table.pitch_class_for(-float(pitch))
                out = Action(yaw, level, 0.0)
            else:
                if self.state != "hold":
                    log.warning("shield: no free bearing after a full turn; stop and hold")
                self.state = "hold"
                out = STOP
        self._pending = (table.yaw_change_rad(out.yaw_class), heading)
        altered = out != policy_action
        if altered and not self._altered:
            self.interventions += 1
        self._altered = altered
        v = self.vehicle
        self._run, self.speed = surge_profile(
            self.speed, out.surge * v.speed_mps, v.period_s, v.surge_accel_mps2
        )
        return out

    def _move_remembered(self, heading) -> None:
        """Carry the remembered sonar echoes and camera points into this period's body frame:
        the last command turned (by the attitude's heading change when known) and then ran its
        distance; forget those older than their memory."""
        turn, last_heading = self._pending
        if heading is not None and last_heading is not None:
            turn = math.remainder(float(heading) - float(last_heading), 2 * math.pi)
        cfg = self.config
        self._echoes = self._carry(self._echoes, turn, cfg.echo_memory_periods)
        for frame, kept in self._camera_pts.items():
            self._camera_pts[frame] = self._carry(kept, turn, cfg.camera_memory_periods)

    def _carry(self, kept: np.ndarray, turn: float, periods: int) -> np.ndarray:
        """Points (x, y, …, age) moved by the last period's turn and run, one period older."""
        if not len(kept):
            return kept
        c, s = math.cos(turn), math.sin(turn)
        moved = kept.copy()
        moved[:, 0] = c * kept[:, 0] + s * kept[:, 1] - self._run
        moved[:, 1] = -s * kept[:, 0] + c * kept[:, 1]
        moved[:, -1] += 1
        keep = (moved[:, -1] <= periods) & (np.hypot(moved[:, 0], moved[:, 1]) <= 20.0)
        return moved[keep]

    def _recall(self, frame: str, seen: np.ndarray | None) -> np.ndarray | None:
        """This period's camera points in ``frame``'s height band (``seen``: all of them in
        that frame, or None), as near as ``depth_factor`` allows, with those remembered there;
        the new ones within ``CAMERA_MEMORY_M`` are kept for ``camera_memory_periods``: a wall
        read at a few metres, where the depth net is surer, stays in the checks as the vehicle
        nears it and the net, with the wall filling the view, reads it farther than it is.

        As near as the factor allows: a point's position in the frame's plane (x, y) divided by
        it, toward the camera, so that a point read too far is checked where it may be, ahead
        and to the side. Heights are taken as read (in the level frame, after levelling): the
        band has its own margin, and raising the seabed's points would put the seabed ahead of
        a low-flying vehicle into its corridor."""
        kept = self._camera_pts[frame]
        pts = None
        if seen is not None:
            pts = self._in_band(seen)  # a copy; the factor leaves heights, so the band first
            pts[:, :2] /= self.config.depth_factor
        if pts is not None and self.config.camera_memory_periods > 0:
            near = pts[np.hypot(pts[:, 0], pts[:, 1]) <= CAMERA_MEMORY_M]
            new = np.zeros((len(near), 4), np.float32)
            new[:, :3] = near
            self._camera_pts[frame] = np.vstack([kept, new])
        if not len(kept):
            return pts
        return kept[:, :3] if pts is None else np.vstack([pts, kept[:, :3]])

    def _in_band(self, pts: np.ndarray) -> np.ndarray:
        """The points in the body's height band, the only ones a corridor can hold (taken once
        a period instead of in every bearing's :meth:`clearance`)."""
        cfg = self.config
        return pts[(pts[:, 2] >= -cfg.below_m) & (pts[:, 2] <= cfg.above_m)]

    def _clear_echoes(self, reading: float, core: float) -> None:
        """Forget the remembered echoes within ``core`` (rad) of the beam's axis nearer than a
        fresh ``reading`` (less ``ECHO_CLEAR_MARGIN_M``): the beam found nothing there, so what
        echoed there before (the seabed ahead of a nose-down vehicle, say) is not ahead now.
        Only the beam's core clears: near its edge a thin post may give no echo."""
        e = self._echoes
        if not len(e):
            return
        in_beam = np.abs(np.arctan2(e[:, 1], e[:, 0])) <= core
        nearer = np.hypot(e[:, 0], e[:, 1]) < reading - ECHO_CLEAR_MARGIN_M
        self._echoes = e[~(in_beam & nearer)]

    def _echo_clearance(self, bearing: float) -> float:
        """Nearest remembered echo inside the corridor along ``bearing`` (inf: none)."""
        e = self._echoes
        if not len(e):
            return math.inf
        c, s = math.cos(bearing), math.sin(bearing)
        x = c * e[:, 0] + s * e[:, 1]
        y = -s * e[:, 0] + c * e[:, 1]
        inside = (x > 0) & (np.abs(y) <= self.config.half_width_m)
        return float(x[inside].min()) if inside.any() else math.inf

    def _pitch_envelope(self, action: Action, pitch: float) -> Action:
        """The pitch class that keeps the pitch within the survey's envelope and, with the sonar
        in use, its half-beam (its beam then covers the level corridor the vehicle flies along at
        a depth limit), or brings it back."""
        table, cfg = self.vehicle.actions, self.config
        lim = math.radians(cfg.max_pitch_deg)
        if self.sensors == "camera+sonar":
            lim = min(lim, math.radians(cfg.sonar_beam_deg) / 2.0)
        want = pitch + table.pitch_change_rad(action.pitch_class)
        if abs(want) <= lim + 1e-9:
            return action
        target = math.copysign(lim, want) if abs(pitch) <= lim + 1e-9 else 0.0
        return replace(action, pitch_class=table.pitch_class_for(target - pitch))

    def _allowed(self, action: Action, room: float) -> Action | None:
        """``action`` at the highest surge (up to its own) whose stopping run fits in ``room``;
        None when even the slow surge does not fit."""
        for s in SURGE_LEVELS:
            if s <= action.surge and self.required_m(self.speed, s) <= room:
                return action if s == action.surge else replace(action, surge=s)
        if action.surge < SURGE_LEVELS[-1] and self.required_m(self.speed, action.surge) <= room:
            return action
        return None
