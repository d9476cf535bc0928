"""The vehicle interface the deploy loop commands, and a dry-run vehicle that only logs.

A vehicle is a context manager: entering connects (and fails with :class:`UivnavError` before
anything is armed when it cannot), leaving sends neutral PWM, disarms if it armed, releases any
RC override and disconnects, whatever happened inside.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from uivnav.actions import Action
from uivnav.deploy.pwm import PwmCommand, PwmConfig, action_to_pwm

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VehicleStatus:
    """What the vehicle last told us. ``heartbeat_age_s`` is ``inf`` before the first one.

    ``attitude`` is (roll, pitch, yaw) in radians as the autopilot reports it (NED, yaw clockwise
    from north); ``position`` is local NED (north, east, down) metres where reported.
    ``foreign_rc`` is non-empty while someone else's RC override is in effect (what differs).
    ``link_warnings`` are standing facts about the link worth one warning each (foreign
    senders ignored, signatures refused); ``foreign_packets`` counts what the link dropped.
    """

    connected: bool = False
    heartbeat_age_s: float = math.inf
    armed: bool = False
    mode: str = ""
    attitude: tuple[float, float, float] | None = None
    position: tuple[float, float, float] | None = None
    message: str = ""
    foreign_rc: str = ""
    link_warnings: tuple[str, ...] = ()
    foreign_packets: int = 0


class VehicleInterface(ABC):
    """Connect / arm / command / disarm one vehicle. Subclasses implement the abstract methods."""

    name = "vehicle"

    @abstractmethod
    def connect(self) -> None:
        """Open the link and wait until the vehicle answers (UivnavError if it does not)."""

    @abstractmethod
    def disconnect(self) -> None:
        """Close the link (idempotent)."""

    @abstractmethod
    def arm(self) -> None: ...

    @abstractmethod
    def disarm(self) -> None: ...

    @abstractmethod
    def set_mode(self, mode: str) -> None: ...

    @abstractmethod
    def send_pwm(self, pwm: PwmCommand) -> None:
        """Command one PWM per DOF (held until the next command or :meth:`release`)."""

    @abstractmethod
    def release(self) -> None:
        """Stop overriding the pilot inputs altogether (no command keeps running)."""

    @abstractmethod
    def status(self) -> VehicleStatus: ...

    def send_action(self, action: Action, config: PwmConfig, period_s: float) -> PwmCommand:
        """Realize ``action`` for one control period of ``period_s``; returns the PWM sent
        first. Here the paper's PWM law, held; a vehicle whose firmware reads the channels
        otherwise (ArduSub's yaw rate) overrides it."""
        pwm = action_to_pwm(action, config)
        self.send_pwm(pwm)
        return pwm

    def neutral(self) -> None:
        """1500 µs on every DOF, at once."""
        self.send_pwm(PwmCommand.neutral())

    def safe_shutdown(self) -> None:
        """Neutral, disarm if armed, release the override; each step tried even if one fails."""
        for step in (self.neutral, self._disarm_if_armed, self.release):
            try:
                step()
            except Exception as exc:  # shutdown must try every step
                log.error("%s: %s during shutdown failed: %s", self.name, step.__name__, exc)

    def _disarm_if_armed(self) -> None:
        if self.status().armed:
            self.disarm()

    def __enter__(self) -> VehicleInterface:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.safe_shutdown()
        finally:
            self.disconnect()


@dataclass
class DryRunVehicle(VehicleInterface):
    """Logs every command instead of sending it; always 'connected' with a fresh heartbeat."""

    mode: str = "ALT_HOLD"
    sent: list[tuple[float, PwmCommand]] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    name = "dry-run"

    def __post_init__(self) -> None:
        self._connected = False
        self._armed = False
        self._overriding = False

    def connect(self) -> None:
        self._connected = True
        self._event("connect")

    def disconnect(self) -> None:
        if self._connected:
            self._event("disconnect")
        self._connected = False

    def arm(self) -> None:
        self._armed = True
        self._event("arm")

    def disarm(self) -> None:
        self._armed = False
        self._event("disarm")

    def set_mode(self, mode: str) -> None:
        self.mode = mode
        self._event(f"mode {mode}")

    def send_pwm(self, pwm: PwmCommand) -> None:
        self.sent.append((time.monotonic(), pwm))
        self._overriding = True
        log.debug("dry-run PWM %s", pwm.as_dict())

    def release(self) -> None:
        if self._overriding:
            self._event("release")
        self._overriding = False

    @property
    def overriding(self) -> bool:
        return self._overriding

    def status(self) -> VehicleStatus:
        return VehicleStatus(
            connected=self._connected,
            heartbeat_age_s=0.0 if self._connected else math.inf,
            armed=self._armed,
            mode=self.mode,
        )

    def _event(self, text: str) -> None:
        self.events.append(text)
        log.info("dry-run vehicle: %s", text)
