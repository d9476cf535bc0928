"""BlueROV2 kinematics: constant surge speed, yaw and pitch changes from the action classes.

Each control period the vehicle applies the commanded heading and pitch change (pitch clamped to
``±max_pitch_deg``), then surges at ``speed_mps`` for ``period_s`` seconds. The motion is swept in
short sub-steps so that a collision with the seabed or an obstacle, or leaving the site, is found
where it happens; the vehicle stops there and the event is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uivnav.actions import Action, ActionTable
from uivnav.errors import UivnavError
from uivnav.sim.world import SiteMap

BODY_CLEARANCE_M = 0.15  # half the BlueROV2's height: hull touches below this altitude


@dataclass(frozen=True)
class Pose:
    """Vehicle pose: position (m, world ENU), heading ψ (rad, CCW from +x), pitch θ (rad, up)."""

    x: float
    y: float
    z: float
    heading: float = 0.0
    pitch: float = 0.0

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z, self.heading, self.pitch], dtype=np.float64)


@dataclass(frozen=True)
class VehicleConfig:
    """Speed, control period and limits shared by every method (issue 3: same vehicle for all)."""

    speed_mps: float = 0.5
    period_s: float = 2.0
    max_pitch_deg: float = 30.0
    max_altitude_m: float = 10.0
    surface_margin_m: float = 0.3
    substep_m: float = 0.05
    actions: ActionTable = field(default_factory=ActionTable)

    def __post_init__(self) -> None:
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


@dataclass(frozen=True)
class StepResult:
    """One control period: the new pose, the swept path (N×3, first row the old position)."""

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


def step(site: SiteMap, pose: Pose, action: Action, config: VehicleConfig) -> StepResult:
    """Apply ``action`` for one control period and sweep the motion for events."""
    table = config.actions
    heading = (pose.heading + table.yaw_change_rad(action.yaw_class)) % (2 * math.pi)
    max_pitch = math.radians(config.max_pitch_deg)
    pitch = float(
        np.clip(pose.pitch + table.pitch_change_rad(action.pitch_class), -max_pitch, max_pitch)
    )
    n = max(1, int(math.ceil(config.step_length_m / config.substep_m)))
    ds = config.step_length_m / n
    direction = np.array(
        [math.cos(pitch) * math.cos(heading), math.cos(pitch) * math.sin(heading), math.sin(pitch)]
    )
    z_top = site.water_depth_m - config.surface_margin_m
    pts = [np.array([pose.x, pose.y, pose.z])]
    collided = out = False
    for _ in range(n):
        p = pts[-1] + ds * direction
        ground = float(site.surface_height(p[0], p[1]))
        p[2] = min(p[2], z_top, ground + config.max_altitude_m)  # the autopilot's depth limits
        if not site.inside(p[0], p[1]):
            out = True
            break
        if p[2] - ground < BODY_CLEARANCE_M:
            collided = True
            break
        pts.append(p)
    last = pts[-1]
    new_pose = Pose(float(last[0]), float(last[1]), float(last[2]), heading, pitch)
    return StepResult(new_pose, np.array(pts), collided, out)
