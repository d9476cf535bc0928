"""ArduSub's pilot-input laws, and the policy's actions realized in the firmware's terms.

In ALT_HOLD ArduSub reads RC input as (ArduSub ``mode_althold.cpp``, ``Attitude.cpp``):

- **yaw, channel 4: a rate.** ``RC_Channel::pwm_to_angle_dz_trim`` maps the PWM past the dead
  zone (``RC4_DZ`` × the pilot gain ``JS_GAIN_DEFAULT``) to ±4500, and
  ``get_pilot_desired_yaw_rate`` multiplies by ``ACRO_YAW_P``, in centidegrees per second:
  ±100 µs turns at about ±33 °/s with the defaults. With no yaw input it holds its heading.
- **pitch, channel 1: a lean-angle setpoint**, ±4500 past the dead zone ``RC1_DZ`` (not scaled
  by the gain) scaled to ``ANGLE_MAX`` — on a frame that
  can pitch (FRAME_CONFIG 2, the Heavy ``vectored_6dof``). The standard ``vectored`` frame
  (FRAME_CONFIG 1) has no pitch authority: channel 1 does nothing.
- **heave, channel 3: a climb rate**: the PWM past ``RC3_DZ`` as a 0..1000 throttle
  (``RC_Channel::pwm_to_range_dz``), whose middle is ``get_control_mid`` (480 with the default
  dead zone), past ``THR_DZ`` × the gain either side, scaled to ``PILOT_SPEED_UP`` /
  ``PILOT_SPEED_DN`` (cm/s) (``Sub::get_pilot_desired_climb_rate``).

The policy's classes are heading and pitch *changes per control period* (docs/design.md).
:class:`FirmwareLaw` realizes them on those terms: yaw by a heading controller closed on
ATTITUDE (a rate for as long as the change needs, through the inverse of the yaw law); pitch on
the Heavy frame as a lean-angle setpoint that accumulates the class steps (the simulator's
pitch state); on the standard frame, which cannot pitch, as the climb rate that pitch would
give at the cruise speed, through heave (the altitude change of the simulator's pitched path,
with the camera level). Surge keeps the PWM law. The same forward laws drive ``sim-vehicle``,
so the emulator answers the driver as the firmware does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uivnav.actions import Action, ActionTable, class_to_steps
from uivnav.deploy.pwm import PWM_NEUTRAL, PwmCommand, PwmConfig, action_to_pwm

STICK_MAX = 4500  # ArduSub's angle-channel range (ROLL_PITCH_YAW_INPUT_MAX)
HALF_RANGE_US = 400  # RCn_MAX − RCn_TRIM with ArduSub's 1100..1900 µs defaults
FRAME_STANDARD = 1  # FRAME_CONFIG: vectored (BlueROV2)
FRAME_HEAVY = 2  # FRAME_CONFIG: vectored_6dof (BlueROV2 Heavy)
FRAMES = {"standard": FRAME_STANDARD, "heavy": FRAME_HEAVY}


@dataclass(frozen=True)
class ArduSubParams:
    """The autopilot parameters the laws use; defaults are ArduSub's."""

    ACRO_YAW_P: float = 3.375
    RC4_DZ: float = 40.0  # ArduSub's radio.cpp: yaw 40, the other channels 30
    RC1_DZ: float = 30.0
    RC3_DZ: float = 30.0
    JS_GAIN_DEFAULT: float = 0.5
    ANGLE_MAX: float = 4500.0  # cd
    THR_DZ: float = 100.0
    PILOT_SPEED_UP: float = 50.0  # cm/s
    PILOT_SPEED_DN: float = 0.0  # cm/s; 0: PILOT_SPEED_UP
    FRAME_CONFIG: float = float(FRAME_STANDARD)
    # SITL's (and sim-vehicle's) clock against the wall's: the law's rates and periods are the
    # vehicle's, so a sped-up simulator is flown as the real vehicle; absent on a real one
    SIM_SPEEDUP: float = 1.0

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(cls.__dataclass_fields__)

    @staticmethod
    def sane(name: str, value: float) -> bool:
        """Whether a value read from the vehicle can drive the laws (a gain or range of 0
        would divide by zero): else the default stands, and the read counts as missing."""
        if not math.isfinite(value):
            return False
        if name in ("ACRO_YAW_P", "ANGLE_MAX", "PILOT_SPEED_UP", "SIM_SPEEDUP"):
            return value > 0
        if name.endswith("_DZ"):
            return 0 <= value < HALF_RANGE_US
        return value >= 0

    @property
    def speedup(self) -> float:
        return max(1.0, float(self.SIM_SPEEDUP))

    @property
    def can_pitch(self) -> bool:
        """The vectored 6-DOF frames (2, and 3: rotated 90°); the others have no pitch mix."""
        return int(self.FRAME_CONFIG) in (FRAME_HEAVY, 3)

    def _dz(self, channel_dz: float) -> float:
        return max(0.0, channel_dz * min(max(self.JS_GAIN_DEFAULT, 0.1), 1.0))

    # --- forward laws: PWM → what the firmware does ----------------------------------------
    def yaw_rate_dps(self, pwm: float) -> float:
        """Commanded yaw rate, °/s clockwise from above, for a channel-4 PWM."""
        return self._stick(pwm, self._dz(self.RC4_DZ)) * self.ACRO_YAW_P / 100.0

    def lean_deg(self, pwm: float) -> float:
        """Commanded pitch lean angle, ° nose-up, for a channel-1 PWM (frames that can pitch)."""
        return self._stick(pwm, self.RC1_DZ) * self.ANGLE_MAX / STICK_MAX / 100.0

    def climb_mps(self, pwm: float) -> float:
        """Commanded climb rate, m/s up, for a channel-3 PWM."""
        throttle = self._throttle(pwm)
        top, bottom = self._throttle_band()
        down = self.PILOT_SPEED_DN or self.PILOT_SPEED_UP
        if throttle > top:
            return self.PILOT_SPEED_UP * (throttle - top) / (1000 - top) / 100.0
        if throttle < bottom:
            return down * (throttle - bottom) / bottom / 100.0
        return 0.0

    def _throttle(self, pwm: float) -> float:
        """Channel 3 as ArduSub's 0..1000 range input past its dead zone."""
        low = PWM_NEUTRAL - HALF_RANGE_US + self.RC3_DZ
        pwm = min(max(pwm, PWM_NEUTRAL - HALF_RANGE_US), PWM_NEUTRAL + HALF_RANGE_US)
        return 1000.0 * (pwm - low) / (2 * HALF_RANGE_US - self.RC3_DZ) if pwm > low else 0.0

    def _throttle_band(self) -> tuple[float, float]:
        """The climb law's dead band (top, bottom) around the stick's middle, 0..1000."""
        mid = int(1000 * (HALF_RANGE_US - self.RC3_DZ) / (2 * HALF_RANGE_US - self.RC3_DZ))
        band = self.THR_DZ * min(max(self.JS_GAIN_DEFAULT, 0.1), 1.0)
        return mid + band, mid - band

    @staticmethod
    def _stick(pwm: float, dz: float) -> float:
        offset = min(max(pwm - PWM_NEUTRAL, -HALF_RANGE_US), HALF_RANGE_US)
        if abs(offset) <= dz:
            return 0.0
        return math.copysign(STICK_MAX * (abs(offset) - dz) / (HALF_RANGE_US - dz), offset)

    # --- inverse laws: what we want → PWM ---------------------------------------------------
    def yaw_pwm(self, rate_dps: float) -> int:
        return self._inverse(rate_dps * 100.0 / self.ACRO_YAW_P, self._dz(self.RC4_DZ))

    def lean_pwm(self, lean_deg: float) -> int:
        return self._inverse(lean_deg * 100.0 * STICK_MAX / self.ANGLE_MAX, self.RC1_DZ)

    def climb_pwm(self, climb_mps: float) -> int:
        """The channel-3 PWM for a climb rate (the inverse of :meth:`climb_mps`)."""
        if climb_mps == 0:
            return PWM_NEUTRAL
        top, bottom = self._throttle_band()
        if climb_mps > 0:
            throttle = top + min(climb_mps * 100.0 / self.PILOT_SPEED_UP, 1.0) * (1000 - top)
        else:
            down = self.PILOT_SPEED_DN or self.PILOT_SPEED_UP
            throttle = bottom + max(climb_mps * 100.0 / down, -1.0) * bottom
        span = 2 * HALF_RANGE_US - self.RC3_DZ
        return round(PWM_NEUTRAL - HALF_RANGE_US + self.RC3_DZ + throttle * span / 1000)

    @staticmethod
    def _inverse(stick: float, dz: float) -> int:
        if stick == 0:
            return PWM_NEUTRAL
        stick = min(abs(stick), STICK_MAX) * (1 if stick > 0 else -1)
        offset = dz + abs(stick) / STICK_MAX * (HALF_RANGE_US - dz)
        # the nearest whole µs, past the dead zone however small the command
        return PWM_NEUTRAL + int(math.copysign(max(math.floor(dz) + 1, round(offset)), stick))


@dataclass(frozen=True)
class FirmwareLawConfig:
    """The heading controller and the pitch realization (docs/deployment.md).

    ``yaw_time_constant_s``: the heading error is closed at error / this (a rate), capped at
    ``max_yaw_rate_dps``; within ``heading_tolerance_deg`` the yaw is left to ArduSub's own
    heading hold. ``max_pitch_deg``: the Heavy frame's lean setpoint and the standard frame's
    virtual pitch are kept within it (the simulator's pitch limit). ``cruise_mps``: the speed
    the standard frame's virtual pitch climbs at.
    """

    yaw_time_constant_s: float = 0.5
    max_yaw_rate_dps: float = 30.0
    heading_tolerance_deg: float = 0.5
    max_pitch_deg: float = 30.0
    cruise_mps: float = 0.5


class FirmwareLaw:
    """Turns one action per control period into the PWM ArduSub needs, updated as the vehicle
    reports its heading (:meth:`update`)."""

    def __init__(
        self,
        params: ArduSubParams,
        pwm_config: PwmConfig,
        config: FirmwareLawConfig | None = None,
        table: ActionTable | None = None,
    ) -> None:
        self.params = params
        self.pwm_config = pwm_config
        self.table = table or ActionTable()
        self.config = config or FirmwareLawConfig()
        self.target_heading: float | None = None  # rad, NED yaw (clockwise from north)
        self.feed_forward_dps = 0.0  # without ATTITUDE: the change spread over the period
        self.pitch_deg = 0.0  # the Heavy lean setpoint / the standard frame's virtual pitch
        self._base = PwmCommand.neutral()

    def command(self, action: Action, yaw_ned: float | None, period_s: float) -> PwmCommand:
        """Take the period's action (``period_s`` of the wall clock); ``yaw_ned`` is the
        vehicle's heading now (None: unknown)."""
        yaw_deg = class_to_steps(action.yaw_class) * self.table.yaw_delta_deg  # clockwise
        pitch_step = class_to_steps(action.pitch_class) * self.table.pitch_delta_deg  # upward
        if yaw_ned is None:
            self.target_heading = None
            self.feed_forward_dps = yaw_deg / (period_s * self.params.speedup)
        else:
            self.target_heading = yaw_ned + math.radians(yaw_deg)
            self.feed_forward_dps = 0.0
        lim = self.config.max_pitch_deg
        self.pitch_deg = min(max(self.pitch_deg + pitch_step, -lim), lim)
        self._base = action_to_pwm(action, self.pwm_config)
        return self.update(yaw_ned)

    def update(self, yaw_ned: float | None) -> PwmCommand:
        """The PWM now: yaw from the heading error, pitch / heave from the frame's law."""
        cfg, p = self.config, self.params
        if self.target_heading is not None and yaw_ned is not None:
            error = math.degrees(math.remainder(self.target_heading - yaw_ned, 2 * math.pi))
            rate = (
                0.0 if abs(error) < cfg.heading_tolerance_deg else error / cfg.yaw_time_constant_s
            )
        else:
            rate = self.feed_forward_dps
        rate = min(max(rate, -cfg.max_yaw_rate_dps), cfg.max_yaw_rate_dps)
        values = dict(self._base.as_dict(), yaw=p.yaw_pwm(rate))
        if p.can_pitch:
            values.update(pitch=p.lean_pwm(self.pitch_deg), heave=PWM_NEUTRAL)
        else:
            climb = cfg.cruise_mps * math.sin(math.radians(self.pitch_deg))
            values.update(pitch=PWM_NEUTRAL, heave=p.climb_pwm(climb))
        lo, hi = self.pwm_config.pwm_min, self.pwm_config.pwm_max
        return PwmCommand(**{k: int(min(max(v, lo), hi)) for k, v in values.items()})

    def reset(self) -> None:
        """Forget the targets (a failsafe: neutral, level)."""
        self.target_heading = None
        self.feed_forward_dps = 0.0
        self.pitch_deg = 0.0
        self._base = PwmCommand.neutral()
