"""BlueROV2 kinematics: constant surge speed, yaw and pitch changes from the action classes.

Each control period the vehicle applies the commanded heading and pitch change (pitch clamped to
``±max_pitch_deg``, the turn to ``max_yaw_rate_dps`` × the period), then surges for ``period_s``
seconds towards the commanded fraction of ``speed_mps`` (``Action.surge``: 1 cruise, 0 stop),
its speed changing at most ``surge_accel_mps2``: the vehicle cannot stop at once, and at zero
speed a yaw class turns it in place. The defaults are a BlueROV2's (docs/safety.md): 30°/s of
yaw rate, a conservative 0.25 m/s² of surge acceleration, so braking from 0.5 m/s takes 2 s
(one period) and 0.5 m. The motion is swept in
short sub-steps so that a collision with the seabed or an obstacle is found where it happens; the
vehicle stops there and the event is reported. Beyond the site map the world goes on as plain sand
(docs/design.md, survey protocol): leaving the map is reported, never a stop.

Two frames (``VehicleConfig.frame``), as ArduSub's: ``heavy`` (the BlueROV2 Heavy, which can
pitch) pitches its body — and its camera — by the pitch classes; ``standard`` (the BlueROV2,
whose thrusters cannot pitch it) keeps its body and camera level and climbs along the same path
by heave: the pitch classes steer the path's angle (``Pose.path_pitch``), not the body.

Drift (:class:`DriftConfig`, off by default): a water current carries the vehicle, its true speed
is off the nominal one by a factor drawn per run, and each period's heading lands off the
commanded one by a random error — what dead reckoning from commands cannot see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uivnav.actions import Action, ActionTable
from uivnav.errors import UivnavError
from uivnav.sim.world import SiteMap

BODY_CLEARANCE_M = 0.15  # half the BlueROV2's height: hull touches below this altitude
FRAMES = ("heavy", "standard")  # VehicleConfig.frame


@dataclass(frozen=True)
class Pose:
    """Vehicle pose: position (m, world ENU), heading ψ (rad, CCW from +x), pitch θ (rad, up)."""

    x: float
    y: float
    z: float
    heading: float = 0.0
    pitch: float = 0.0
    surge_mps: float | None = None  # forward speed now (m/s); None: the config's cruise speed
    # the standard frame's path angle (rad, up), which its pitch classes steer while the body
    # stays level; None: the path follows the body's pitch (the Heavy frame)
    path_pitch: float | None = None

    @property
    def steered_pitch(self) -> float:
        """The pitch the pitch classes change: the path's on the standard frame, else the body's."""
        return self.pitch if self.path_pitch is None else self.path_pitch

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z, self.heading, self.pitch], dtype=np.float64)


@dataclass(frozen=True)
class DriftConfig:
    """What carries the vehicle off its commanded track: a current of ``current_mps`` in a
    direction drawn per run, a speed factor drawn uniformly in ``1 ± speed_error`` per run, and
    a heading error drawn each period, normal with ``heading_noise_deg`` standard deviation."""

    # water current, m/s (a seeded random direction per run; dead reckoning misses it)
    current_mps: float = 0.0
    speed_error: float = 0.0  # true speed off the nominal by a factor drawn in 1 ± this per run
    heading_noise_deg: float = 0.0  # standard deviation of each period's heading error, deg

    def __post_init__(self) -> None:
        for name, top in (("current_mps", 2.0), ("speed_error", 0.5), ("heading_noise_deg", 45.0)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= top):
                raise UivnavError(f"{name} must be a number in [0, {top:g}], got {value!r}")

    @property
    def active(self) -> bool:
        return bool(self.current_mps or self.speed_error or self.heading_noise_deg)

    def draw(self, rng: np.random.Generator) -> Drift:
        """One run's realisation (the current's direction and the speed factor)."""
        angle = rng.uniform(0.0, 2 * math.pi)
        factor = 1.0 + rng.uniform(-self.speed_error, self.speed_error)
        current = (self.current_mps * math.cos(angle), self.current_mps * math.sin(angle))
        return Drift(current, factor, math.radians(self.heading_noise_deg), rng)


@dataclass
class Drift:
    """One run's drift: current (m/s, east and north), speed factor, heading error std (rad)."""

    current: tuple[float, float]
    speed_factor: float
    heading_sigma: float
    rng: np.random.Generator

    def heading_error(self) -> float:
        return float(self.rng.normal(0.0, self.heading_sigma)) if self.heading_sigma else 0.0


@dataclass(frozen=True)
class VehicleConfig:
    """Speed, control period and limits shared by every method (issue 3: same vehicle for all)."""

    speed_mps: float = 0.5  # cruise speed, m/s
    period_s: float = 2.0  # control period (one action each), s
    max_pitch_deg: float = 30.0  # largest pitch, deg
    max_altitude_m: float = 10.0  # highest altitude above the seabed, m
    surface_margin_m: float = 0.3  # closest approach to the surface, m
    substep_m: float = 0.05  # collision-check step along the path, m
    actions: ActionTable = field(default_factory=ActionTable)
    drift: DriftConfig = field(default_factory=DriftConfig)
    max_yaw_rate_dps: float = 30.0  # fastest turn, deg/s
    surge_accel_mps2: float = 0.25  # surge acceleration and braking, m/s²
    # heavy: the pitch classes pitch the body and camera; standard: the body stays level and
    # the classes steer the path's climb (heave), as on a BlueROV2 that cannot pitch
    frame: str = "heavy"

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise UivnavError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        for name, top in (("max_yaw_rate_dps", 180.0), ("surge_accel_mps2", 10.0)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 < value <= top):
                raise UivnavError(f"{name} must be a number in (0, {top:g}], got {value!r}")
        if not 0 < self.speed_mps <= 5:
            raise UivnavError(f"speed_mps must be in (0, 5], got {self.speed_mps}")
        if not 0 < self.period_s <= 60:
            raise UivnavError(f"period_s must be in (0, 60], got {self.period_s}")
        if not 0 <= self.max_pitch_deg <= 80:
            raise UivnavError(f"max_pitch_deg must be in [0, 80], got {self.max_pitch_deg}")
        if self.max_altitude_m <= 0:
            raise UivnavError(f"max_altitude_m must be positive, got {self.max_altitude_m}")
        if not 0 < self.substep_m <= 1:
            raise UivnavError(f"substep_m must be in (0, 1], got {self.substep_m}")

    @property
    def step_length_m(self) -> float:
        return self.speed_mps * self.period_s

    @property
    def stopping_distance_m(self) -> float:
        """Distance to brake from cruise to a stop at ``surge_accel_mps2``: v² / 2a."""
        return self.speed_mps**2 / (2.0 * self.surge_accel_mps2)


def surge_profile(u0: float, u1: float, period_s: float, accel: float) -> tuple[float, float]:
    """(distance, end speed) of one period that ramps the speed from ``u0`` towards ``u1`` at
    ``accel`` m/s² and holds it once reached (the surge limit of :func:`step`)."""
    t_ramp = min(period_s, abs(u1 - u0) / accel)
    u_end = u0 + math.copysign(accel * t_ramp, u1 - u0)
    return 0.5 * (u0 + u_end) * t_ramp + u_end * (period_s - t_ramp), u_end


def stopping_run_m(u0: float, u1: float, period_s: float, accel: float) -> float:
    """Distance one period commanded at ``u1`` from ``u0`` covers, plus the braking to a stop
    after it: the clearance such a command needs (the safety layer's and the teacher's rule)."""
    run, u_end = surge_profile(u0, u1, period_s, accel)
    return run + u_end**2 / (2.0 * accel)


@dataclass(frozen=True)
class StepResult:
    """One control period: the new pose, the swept path (N×3, first row the old position);
    ``out_of_site``: some of the swept path lies beyond the site map (the run goes on)."""

    pose: Pose
    path: np.ndarray
    collided: bool
    out_of_site: bool

    @property
    def distance_m(self) -> float:
        """Ground-track (horizontal) distance of the swept path."""
        return float(np.linalg.norm(np.diff(self.path[:, :2], axis=0), axis=1).sum())


def start_pose(site: SiteMap) -> Pose:
    """The site's start pose as a vehicle pose (level)."""
    s = site.start
    return Pose(s.x_m, s.y_m, site.start_pose_z(), math.radians(s.heading_deg), 0.0)


def altitude(site: SiteMap, pose: Pose) -> float:
    """Height of the vehicle above whatever is beneath it (seabed, OOI or obstacle top)."""
    return float(pose.z - site.surface_height(pose.x, pose.y))


def step(
    site: SiteMap, pose: Pose, action: Action, config: VehicleConfig, drift: Drift | None = None
) -> StepResult:
    """Apply ``action`` for one control period and sweep the motion for events (``drift``: the
    run's current, speed factor and heading errors; None: none)."""
    table = config.actions
    max_turn = math.radians(config.max_yaw_rate_dps) * config.period_s
    heading = pose.heading + float(
        np.clip(table.yaw_change_rad(action.yaw_class), -max_turn, max_turn)
    )
    if drift is not None:
        heading += drift.heading_error()
    heading %= 2 * math.pi
    max_pitch = math.radians(config.max_pitch_deg)
    pitch = float(
        np.clip(
            pose.steered_pitch + table.pitch_change_rad(action.pitch_class), -max_pitch, max_pitch
        )
    )
    u0 = config.speed_mps if pose.surge_mps is None else pose.surge_mps
    length, u_end = surge_profile(
        u0, action.surge * config.speed_mps, config.period_s, config.surge_accel_mps2
    )
    direction = np.array(
        [math.cos(pitch) * math.cos(heading), math.cos(pitch) * math.sin(heading), math.sin(pitch)]
    )
    # sub-steps no longer than substep_m, so a collision is found where it happens
    if drift is None:
        n = max(1, int(math.ceil(length / config.substep_m)))
        move = (length / n) * direction
    else:  # the vehicle's own run at its true speed, plus what the current carries it
        total = length * drift.speed_factor * direction
        total[:2] += np.array(drift.current) * config.period_s
        n = max(1, int(math.ceil(float(np.linalg.norm(total)) / config.substep_m)))
        move = total / n
    z_top = site.water_depth_m - config.surface_margin_m
    pts = [np.array([pose.x, pose.y, pose.z])]
    collided = out = False
    for _ in range(n):
        if not move.any():
            break  # stopped in place: nothing to sweep
        p = pts[-1] + move
        ground = float(site.surface_height(p[0], p[1]))
        p[2] = min(p[2], z_top, ground + config.max_altitude_m)  # the autopilot's depth limits
        out = out or not site.inside(p[0], p[1])
        if p[2] - ground < BODY_CLEARANCE_M:
            collided = True
            break
        pts.append(p)
    last = pts[-1]
    level = config.frame == "standard"
    new_pose = Pose(
        float(last[0]),
        float(last[1]),
        float(last[2]),
        heading,
        0.0 if level else pitch,
        0.0 if collided else u_end,
        pitch if level else None,
    )
    return StepResult(new_pose, np.array(pts), collided, out)
