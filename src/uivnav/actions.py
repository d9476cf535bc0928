"""The paper's action classes: the one place that maps class ids to angles.

Yaw class ``c`` in 0..6 is a heading change of ``(3 - c) * delta`` *clockwise* (class 0 = 15°
right, 3 = straight, 6 = 15° left with delta = 5°). Pitch class ``c`` is a pitch change of
``(3 - c) * delta`` *upward*. Inside the project headings are counter-clockwise from +x, so a
clockwise yaw change is a negative change of heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uivnav.errors import UivnavError

N_CLASSES = 7
CENTER_CLASS = 3
DEFAULT_DELTA_DEG = 5.0


def class_to_steps(c: int) -> int:
    """Signed number of delta steps of a class: 3 - c (positive = clockwise / upward)."""
    if not 0 <= int(c) < N_CLASSES:
        raise UivnavError(f"action class {c!r} is outside 0..{N_CLASSES - 1}")
    return CENTER_CLASS - int(c)


def steps_to_class(steps: int) -> int:
    """Inverse of :func:`class_to_steps`, clipped into the valid classes."""
    return int(np.clip(CENTER_CLASS - int(round(steps)), 0, N_CLASSES - 1))


@dataclass(frozen=True)
class ActionTable:
    """Class-to-angle table; recorded in every policy checkpoint."""

    yaw_delta_deg: float = DEFAULT_DELTA_DEG
    pitch_delta_deg: float = DEFAULT_DELTA_DEG

    def __post_init__(self) -> None:
        for name in ("yaw_delta_deg", "pitch_delta_deg"):
            value = getattr(self, name)
            if not 0.0 < value <= 30.0:
                raise UivnavError(f"{name} must be in (0, 30] degrees, got {value!r}")

    def yaw_change_rad(self, yaw_class: int) -> float:
        """Change of the CCW heading ψ (radians) for a yaw class: clockwise is negative."""
        return -class_to_steps(yaw_class) * math.radians(self.yaw_delta_deg)

    def pitch_change_rad(self, pitch_class: int) -> float:
        """Change of pitch θ (radians, nose-up positive) for a pitch class."""
        return class_to_steps(pitch_class) * math.radians(self.pitch_delta_deg)

    def yaw_class_for(self, heading_change_rad: float) -> int:
        """The class whose CCW heading change is nearest to ``heading_change_rad``."""
        return steps_to_class(-heading_change_rad / math.radians(self.yaw_delta_deg))

    def pitch_class_for(self, pitch_change_rad: float) -> int:
        """The class whose upward pitch change is nearest to ``pitch_change_rad``."""
        return steps_to_class(pitch_change_rad / math.radians(self.pitch_delta_deg))

    def yaw_labels(self) -> list[str]:
        """Human-readable labels per yaw class, e.g. ``15° R``, ``0°``, ``15° L``."""
        return [_label(class_to_steps(c) * self.yaw_delta_deg, "R", "L") for c in range(N_CLASSES)]

    def pitch_labels(self) -> list[str]:
        """Human-readable labels per pitch class, e.g. ``15° up``, ``0°``, ``15° down``."""
        return [
            _label(class_to_steps(c) * self.pitch_delta_deg, "up", "down") for c in range(N_CLASSES)
        ]

    def to_dict(self) -> dict:
        return {"yaw_delta_deg": self.yaw_delta_deg, "pitch_delta_deg": self.pitch_delta_deg}


def _label(deg: float, positive: str, negative: str) -> str:
    if deg == 0:
        return "0°"
    return f"{abs(deg):g}° {positive if deg > 0 else negative}"


def mirror_yaw_class(yaw_class: int) -> int:
    """Yaw class of the horizontally mirrored image: right turns become left turns."""
    class_to_steps(yaw_class)
    return N_CLASSES - 1 - int(yaw_class)


@dataclass(frozen=True)
class Action:
    """One command: a yaw class and a pitch class (0..6 each, 3 = hold) and a surge command.

    ``surge`` is the commanded forward speed as a fraction of the vehicle's cruise speed, in
    [0, 1]: 1 cruise (the paper's constant surge), 0.5 slow, 0 stop (yaw classes then turn the
    vehicle in place). The policy predicts only the two classes (``as_array``); surge is set by
    the safety layer (:mod:`uivnav.policy.shield`) or a teacher, and stored beside the classes.
    """

    yaw_class: int = CENTER_CLASS
    pitch_class: int = CENTER_CLASS
    surge: float = 1.0

    def __post_init__(self) -> None:
        class_to_steps(self.yaw_class)
        class_to_steps(self.pitch_class)
        if isinstance(self.surge, bool) or not (
            isinstance(self.surge, (int, float, np.floating)) and 0.0 <= self.surge <= 1.0
        ):
            raise UivnavError(
                f"surge must be a fraction of cruise speed in [0, 1], got {self.surge!r}"
            )

    def as_array(self) -> np.ndarray:
        """The two classes, as a Gymnasium ``MultiDiscrete([7, 7])`` sample (no surge)."""
        return np.array([self.yaw_class, self.pitch_class], dtype=np.int64)

    @classmethod
    def from_array(cls, a, surge: float = 1.0) -> Action:
        return cls(int(a[0]), int(a[1]), float(surge))


HOLD = Action(CENTER_CLASS, CENTER_CLASS)
STOP = Action(CENTER_CLASS, CENTER_CLASS, 0.0)
"""Hold heading and pitch at zero surge: the vehicle brakes to a stop and stays (neutral)."""
