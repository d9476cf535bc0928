"""The paper's PWM law: command c → velocity ν = c·α → PWM_η = 1500 µs + k_η·ν, per DOF.

The degrees of freedom are pitch, yaw, surge and heave (the paper's four). Our actions map to
commands as: yaw command = ``3 - yaw_class`` (signed steps, clockwise positive), pitch command
= ``3 - pitch_class`` (steps, upward positive), surge = ``surge_command × Action.surge`` (the
cruise command scaled by the commanded fraction of cruise speed: 1 cruise, 0 neutral, so a
stopped vehicle turns in place), heave = a constant command (0 by default: the autopilot holds
depth). With positive gains a PWM above
1500 µs means yaw right (clockwise seen from above), nose up, forward and up; a negative gain
reverses a channel (gains are found experimentally on the vehicle, as in the paper).

Every PWM leaves through :func:`clamp_pwm`: it is rounded and clamped into ``[pwm_min,
pwm_max]``, which itself can never be wider than ArduSub's 1100–1900 µs input range; a
non-finite value becomes neutral.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from uivnav.actions import Action, class_to_steps
from uivnav.errors import UivnavError

PWM_NEUTRAL = 1500
PWM_HARD_MIN = 1100
PWM_HARD_MAX = 1900
DOFS = ("pitch", "yaw", "surge", "heave")


@dataclass(frozen=True)
class PwmConfig:
    """Gains k_η (µs per unit of ν), α, the constant surge/heave commands and the clamp."""

    alpha: float = 1.0  # ν = c·α
    gain_pitch: float = 100.0  # µs per unit ν, pitch
    gain_yaw: float = 100.0  # µs per unit ν, yaw
    gain_surge: float = 100.0  # µs per unit ν, surge
    gain_heave: float = 100.0  # µs per unit ν, heave
    surge_command: float = 1.0  # constant forward command c
    heave_command: float = 0.0  # constant heave command c (0: none)
    pwm_min: int = PWM_HARD_MIN  # PWM clamp, lowest µs
    pwm_max: int = PWM_HARD_MAX  # PWM clamp, highest µs

    def __post_init__(self) -> None:
        for name in ("alpha", "surge_command", "heave_command") + tuple(f"gain_{d}" for d in DOFS):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UivnavError(f"PWM {name} must be a finite number, got {value!r}")
        if self.alpha <= 0:
            raise UivnavError(f"PWM alpha must be positive, got {self.alpha!r}")
        for name in ("pwm_min", "pwm_max"):
            value = getattr(self, name)
            if not isinstance(value, int) or not PWM_HARD_MIN <= value <= PWM_HARD_MAX:
                raise UivnavError(
                    f"{name} must be an integer in [{PWM_HARD_MIN}, {PWM_HARD_MAX}] µs, "
                    f"got {value!r}"
                )
        if not self.pwm_min < PWM_NEUTRAL < self.pwm_max:
            raise UivnavError(
                f"PWM clamp [{self.pwm_min}, {self.pwm_max}] must contain neutral {PWM_NEUTRAL} "
                "strictly inside"
            )

    def gain(self, dof: str) -> float:
        if dof not in DOFS:
            raise UivnavError(f"unknown degree of freedom {dof!r}; known: {', '.join(DOFS)}")
        return float(getattr(self, f"gain_{dof}"))

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class PwmCommand:
    """One PWM value (µs) per degree of freedom, already clamped."""

    pitch: int = PWM_NEUTRAL
    yaw: int = PWM_NEUTRAL
    surge: int = PWM_NEUTRAL
    heave: int = PWM_NEUTRAL

    @classmethod
    def neutral(cls) -> PwmCommand:
        return cls()

    @property
    def is_neutral(self) -> bool:
        return all(v == PWM_NEUTRAL for v in self.as_dict().values())

    def as_dict(self) -> dict[str, int]:
        return {d: int(getattr(self, d)) for d in DOFS}


def clamp_pwm(value: float, config: PwmConfig) -> int:
    """Round and clamp one PWM value into the configured range; NaN/inf → neutral."""
    if not math.isfinite(value):
        return PWM_NEUTRAL
    return int(min(max(round(value), config.pwm_min), config.pwm_max))


def commands_to_pwm(commands: dict[str, float], config: PwmConfig) -> PwmCommand:
    """PWM_η = 1500 + k_η·(c_η·α) for each DOF (missing DOFs are neutral), clamped."""
    unknown = set(commands) - set(DOFS)
    if unknown:
        raise UivnavError(f"unknown degree(s) of freedom {sorted(unknown)}; known: {DOFS}")
    values = {}
    for dof in DOFS:
        c = float(commands.get(dof, 0.0))
        nu = c * config.alpha
        values[dof] = clamp_pwm(PWM_NEUTRAL + config.gain(dof) * nu, config)
    return PwmCommand(**values)


def action_commands(action: Action, config: PwmConfig) -> dict[str, float]:
    """The commands c per DOF for one action (signed class steps, the cruise surge command
    scaled by the action's surge, constant heave)."""
    return {
        "pitch": float(class_to_steps(action.pitch_class)),
        "yaw": float(class_to_steps(action.yaw_class)),
        "surge": config.surge_command * float(action.surge),
        "heave": config.heave_command,
    }


def action_to_pwm(action: Action, config: PwmConfig) -> PwmCommand:
    """The paper's law applied to one action."""
    return commands_to_pwm(action_commands(action, config), config)


def pwm_to_command(pwm: float, dof: str, config: PwmConfig) -> float:
    """Inverse of the law for one DOF: c = (PWM − 1500) / (k_η·α); 0 where the gain is 0."""
    k = config.gain(dof)
    if k == 0:
        return 0.0
    return (float(pwm) - PWM_NEUTRAL) / (k * config.alpha)
