"""The deploy loop: camera frames → Navigator → PWM law → vehicle, at a fixed rate, failing safe.

Hardware- and ROS-free: it talks to a :class:`~uivnav.deploy.sources.FrameSource`, anything
with ``act(rgb) -> Action`` (the Navigator; ``last_ir`` is recorded when it has one) and a
:class:`~uivnav.deploy.vehicle.VehicleInterface`. The MAVLink driver and the ROS 2 node are
thin shells around it.

Order of a run: connect the vehicle and open the source (unreachable → UivnavError), wait for a
first frame and check its size (wrong → UivnavError), and only then set the mode and arm.
Between ticks the loop polls at ``poll_hz`` so failsafes act at once, not at the next tick:

- a frame older than ``frame_timeout_s`` (frozen or missing camera), a vehicle heartbeat older
  than ``heartbeat_timeout_s``, another ground station's RC override in effect, a Navigator
  that raises, a source or link error → neutral PWM (1500 µs) at once and a message; commands
  resume if the fault clears, and if it lasts ``grace_s`` the vehicle is disarmed and the run
  ends. Causes are tracked as a set of kinds: one event when the set changes (naming every
  active cause), none while it stays the same;
- Ctrl-C (SIGINT), SIGTERM or :meth:`DeployLoop.request_stop` → neutral at once, disarm after
  ``grace_s`` (a second Ctrl-C disarms at once).

Whatever happens, the ``finally`` path sends neutral, disarms and releases the RC override.
"""

from __future__ import annotations

import logging
import math
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np

from uivnav.actions import HOLD, Action
from uivnav.deploy.pwm import PwmCommand, PwmConfig, action_to_pwm
from uivnav.deploy.sources import FrameSource, conform_frame
from uivnav.deploy.vehicle import VehicleInterface
from uivnav.errors import UivnavError
from uivnav.sensors import Attitude

log = logging.getLogger(__name__)

_LEVELS = {"info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}
DEFAULT_FRAME_SIZE = (160, 120)  # DESIGN.md camera; used when the navigator does not say


class NavigatorLike(Protocol):
    def act(self, rgb: np.ndarray, *, attitude: Attitude | None = None) -> Action: ...


class HoldNavigator:
    """A constant navigator (always HOLD: straight, level) for testing the loop and the link
    only; it does not navigate. ``uivnav deploy --navigator hold`` uses it."""

    last_ir = None

    def act(self, rgb: np.ndarray, *, attitude: Attitude | None = None) -> Action:
        return HOLD


@dataclass(frozen=True)
class LoopConfig:
    """Rate, failsafe timeouts and run limits. ``rate_hz`` defaults to the paper's 0.5 Hz."""

    rate_hz: float = 0.5  # control rate in Hz (paper: 0.5)
    frame_timeout_s: float = 0.5  # stale-frame failsafe, s
    heartbeat_timeout_s: float = 3.0  # lost-link failsafe, s
    grace_s: float = 3.0  # neutral → disarm delay, s
    first_frame_timeout_s: float = 10.0  # wait for the first frame, s
    poll_hz: float = 20.0  # frame-source polling rate, Hz
    # frame size W H the policy expects (default: the policy's)
    frame_size: tuple[int, int] | None = None
    resize: bool = False  # centre-crop + resize frames of another size
    mode: str | None = "ALT_HOLD"  # ArduSub mode set before arming
    dry_run: bool = False  # connect, but never arm or send
    max_ticks: int | None = None  # stop after N control ticks
    duration_s: float | None = None  # stop after S seconds
    pwm: PwmConfig = field(default_factory=PwmConfig)
    # the planned survey area the memory's search keeps to: WEST SOUTH EAST NORTH edges, metres
    # east and north of the launch point (docs/memory.md); None: no area, the search spirals
    survey_box_m: tuple[float, float, float, float] | None = None
    # the safety layer takes the camera's clearance as this many times nearer than the depth
    # net predicts (None: its default, 1.25; docs/safety.md says how to measure your camera's)
    depth_factor: float | None = None

    def __post_init__(self) -> None:
        if self.survey_box_m is not None:
            from uivnav.perception.memory import MemoryConfig

            MemoryConfig(survey_box_m=self.survey_box_m)
        if self.depth_factor is not None:
            from uivnav.policy.shield import ShieldConfig

            ShieldConfig(depth_factor=self.depth_factor)
        if not (isinstance(self.rate_hz, (int, float)) and 0 < self.rate_hz <= 100):
            raise UivnavError(f"rate must be in (0, 100] Hz, got {self.rate_hz!r}")
        for name in ("frame_timeout_s", "heartbeat_timeout_s", "first_frame_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v <= 3600):
                raise UivnavError(f"{name} must be in (0, 3600] s, got {v!r}")
        if not (isinstance(self.grace_s, (int, float)) and 0 <= self.grace_s <= 60):
            raise UivnavError(f"grace_s must be in [0, 60] s, got {self.grace_s!r}")
        if not 1 <= self.poll_hz <= 1000:
            raise UivnavError(f"poll_hz must be in [1, 1000], got {self.poll_hz!r}")
        if self.frame_size is not None:
            w, h = self.frame_size
            if not (8 <= w <= 4096 and 8 <= h <= 4096):
                raise UivnavError(f"frame_size must be 8..4096 px, got {self.frame_size!r}")
        if self.max_ticks is not None and self.max_ticks < 1:
            raise UivnavError(f"max_ticks must be at least 1, got {self.max_ticks!r}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise UivnavError(f"duration_s must be positive, got {self.duration_s!r}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class TickRecord:
    """What one control tick did (also the MCAP ``/uivnav/tick`` message)."""

    tick: int
    t: float
    state: str
    yaw_class: int | None
    pitch_class: int | None
    pwm: dict
    frame_age_s: float | None
    heartbeat_age_s: float | None
    armed: bool
    mode: str
    attitude: tuple | None
    latency_s: float = 0.0
    memory: dict | None = None  # the survey memory: dead-reckoned x, y (m), heading, cells
    surge: float | None = None  # the action's surge command (fraction of cruise speed)
    shield: dict | None = None  # the safety layer: state, interventions, clearance_m, sensors

    def to_dict(self) -> dict:
        return asdict(self)


class Observer(Protocol):
    def on_tick(self, record: TickRecord, frame: np.ndarray | None, ir) -> None: ...
    def on_event(self, level: str, message: str) -> None: ...


@dataclass
class RunSummary:
    """How a run ended: ``reason`` is done | source ended | interrupted | failsafe: …"""

    reason: str
    ticks: int
    commands: int
    failsafes: list[str]
    duration_s: float

    @property
    def ok(self) -> bool:
        return self.reason in ("done", "source ended")


class RecorderObserver:
    """Adapts :class:`uivnav.deploy.recording.Recorder` to the loop's observer interface."""

    def __init__(self, recorder) -> None:
        self.recorder = recorder

    def on_tick(self, record: TickRecord, frame, ir) -> None:
        self.recorder.tick(record.to_dict(), frame, ir)

    def on_event(self, level: str, message: str) -> None:
        self.recorder.event(level, message)


class StatusLine:
    """Live one-line status on a terminal (overwritten in place), plain lines otherwise."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stderr
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def on_tick(self, r: TickRecord, frame, ir) -> None:
        p = r.pwm
        age = "-" if r.frame_age_s is None else f"{r.frame_age_s:.2f}s"
        hb = "-" if r.heartbeat_age_s is None else f"{r.heartbeat_age_s:.1f}s"
        act = "-" if r.yaw_class is None else f"{r.yaw_class}/{r.pitch_class}"
        line = (
            f"t={r.t:7.1f}s tick {r.tick:5d} {r.state:9s} yaw/pitch {act:3s} "
            f"PWM P{p['pitch']} Y{p['yaw']} S{p['surge']} H{p['heave']} "
            f"frame {age} hb {hb} {'ARMED' if r.armed else 'disarmed'} {r.mode}"
        )
        self.stream.write(("\r" + line + "\x1b[K") if self._tty else line + "\n")
        self.stream.flush()

    def on_event(self, level: str, message: str) -> None:
        self.stream.write(("\n" if self._tty else "") + f"[{level}] {message}\n")
        self.stream.flush()


def reported_attitude(attitude: tuple | None) -> Attitude | None:
    """ArduSub's ATTITUDE (roll, pitch, yaw; NED, yaw clockwise from north) as the heading
    (CCW from east) and pitch the survey memory dead-reckons with; None when not reported."""
    if attitude is None:
        return None
    _, pitch, yaw = attitude
    return Attitude(math.pi / 2 - float(yaw), float(pitch))


def memory_state(navigator) -> dict | None:
    """What the Navigator's survey memory holds now, for the recording (None: no memory)."""
    memory = getattr(navigator, "memory", None)
    if memory is None:
        return None
    dr = memory.dr
    return {
        "x_m": dr.x,
        "y_m": dr.y,
        "heading_rad": dr.heading,
        "imaged_cells": memory.imaged_cells,
        "attitude_missing": memory.attitude_missing,
        "survey_box_in_use": memory.area is not None,  # given, and ATTITUDE every period
    }


def shield_status(navigator) -> dict | None:
    """The navigator's safety layer this tick (None without one), for the recording."""
    shield = getattr(navigator, "shield", None)
    if shield is None:
        return None
    return {
        "state": shield.state,
        "interventions": shield.interventions,
        "clearance_m": shield.last_clearance,
        "sensors": shield.sensors,
    }


def navigator_frame_size(navigator) -> tuple[int, int]:
    """(width, height) the navigator expects: its ``camera`` if it has one, else 160×120."""
    cam = getattr(navigator, "camera", None)
    if cam is not None and hasattr(cam, "width") and hasattr(cam, "height"):
        return int(cam.width), int(cam.height)
    return DEFAULT_FRAME_SIZE


class DeployLoop:
    """``DeployLoop(source, navigator, vehicle, config).run() -> RunSummary``."""

    def __init__(
        self,
        source: FrameSource,
        navigator: NavigatorLike,
        vehicle: VehicleInterface,
        config: LoopConfig | None = None,
        observers: list[Observer] | tuple = (),
        sonar=None,
    ) -> None:
        self.source, self.navigator, self.vehicle = source, navigator, vehicle
        self.sonar = sonar  # anything with read() -> metres, inf or None (uivnav.deploy.ping)
        self.config = config or LoopConfig()
        self.observers = list(observers)
        self.frame_size = self.config.frame_size or navigator_frame_size(navigator)
        self._stop_reason: str | None = None
        self._stop_event = threading.Event()
        self._t0 = time.monotonic()
        self._commanding = False
        self._ticks = 0
        self._active: dict[str, str] = {}  # failsafe cause kind → its latest message
        self._fault_since = 0.0
        self.sent: list[tuple[float, PwmCommand]] = []
        self.failsafes: list[str] = []
        self._link_warned: set[str] = set()

    # --- public ---------------------------------------------------------------------------
    def request_stop(self, reason: str = "stop requested") -> None:
        """Stop from another thread (or a signal handler): neutral, then disarm after grace."""
        self._stop_reason = reason
        self._stop_event.set()

    def run(self) -> RunSummary:
        cfg = self.config
        self._t0 = time.monotonic()
        self._ticks = 0
        reason = "done"
        self.vehicle.connect()  # unreachable → UivnavError, nothing armed
        try:
            with self.source:
                try:
                    _, rgb = self._first_frame()
                    conform_frame(rgb, *self.frame_size, cfg.resize)  # wrong size: error, unarmed
                    self._commanding = True
                    self._prepare_vehicle()
                    if getattr(self.navigator, "shield", None) is not None:
                        uses = "camera+sonar" if self.sonar is not None else "camera only"
                        self._event("info", f"safety layer on: {uses}")
                    if callable(getattr(self.navigator, "reset", None)):
                        self.navigator.reset()  # a new run: no smoothing state carried over
                    reason = self._control()
                except KeyboardInterrupt:
                    reason = self._stop_reason or "interrupted"
                    self._neutral(f"{reason}: neutral now, disarming after {cfg.grace_s:g} s")
                    self._grace_then_disarm()
                finally:
                    if self._commanding:
                        self._neutral_quiet()
        finally:
            if self._commanding and not cfg.dry_run:
                self.vehicle.safe_shutdown()  # neutral, disarm if armed, release the override
            self.vehicle.disconnect()
        ticks = self._ticks  # counted as they are recorded, so an interrupt reports them too
        summary = RunSummary(
            reason, ticks, len(self.sent), list(self.failsafes), time.monotonic() - self._t0
        )
        self._event("info", f"run ended: {reason} after {ticks} ticks")
        return summary

    # --- phases ---------------------------------------------------------------------------
    def _first_frame(self) -> tuple[float, np.ndarray]:
        deadline = time.monotonic() + self.config.first_frame_timeout_s
        while time.monotonic() < deadline:
            frame = self.source.read()
            if frame is not None:
                return frame
            if self.source.finished:
                break
            time.sleep(0.02)
        raise UivnavError(
            f"no frame from the {self.source.name} source within "
            f"{self.config.first_frame_timeout_s:g} s; nothing was armed"
            + (f" ({self.source.error})" if getattr(self.source, "error", "") else "")
        )

    def _prepare_vehicle(self) -> None:
        cfg = self.config
        if cfg.dry_run:
            self._event("info", "dry run: commands are logged, never sent; vehicle not armed")
            return
        st = self.vehicle.status()
        if st.heartbeat_age_s > cfg.heartbeat_timeout_s:
            raise UivnavError(f"vehicle heartbeat is {st.heartbeat_age_s:.1f} s old; not arming")
        if cfg.mode:
            self.vehicle.set_mode(cfg.mode)
        self.vehicle.neutral()
        self.vehicle.arm()
        self._event("info", f"armed in {cfg.mode or st.mode}; running at {cfg.rate_hz:g} Hz")

    def _control(self) -> str:
        cfg = self.config
        installed = self._install_sigterm()
        next_tick = time.monotonic()
        tick_error: tuple[str, str] | None = None
        try:
            while True:
                now = time.monotonic()
                if self._stop_event.is_set():
                    raise KeyboardInterrupt
                if cfg.max_ticks is not None and self._ticks >= cfg.max_ticks and now >= next_tick:
                    return "done"  # the last command has had its full period
                if cfg.duration_s is not None and now - self._t0 >= cfg.duration_s:
                    return "done"
                frame, source_fault = self._read()
                if self.source.finished:
                    return "source ended"
                status = self.vehicle.status()
                self._warn_link(status)
                causes = self._causes(now, frame, status, source_fault)
                self._update_causes(now, {**causes, **dict([tick_error] if tick_error else [])})
                if self._active and now - self._fault_since >= cfg.grace_s:
                    what = self._describe(self._active)
                    self._event("error", f"{what} for {cfg.grace_s:g} s: disarming")
                    self._disarm()
                    return f"failsafe: {what}"
                if now >= next_tick:
                    next_tick = max(next_tick + cfg.period_s, now)
                    tick_error = self._tick(self._ticks, now, frame, status, causes)
                    self._ticks += 1
                    if tick_error:
                        self._update_causes(now, {**causes, tick_error[0]: tick_error[1]})
                wait = min(next_tick, time.monotonic() + 1.0 / cfg.poll_hz) - time.monotonic()
                self._stop_event.wait(max(0.0, wait))
        finally:
            for sig, previous in (installed or {}).items():
                signal.signal(sig, previous)

    @staticmethod
    def _describe(causes: dict[str, str]) -> str:
        return "; ".join(causes.values())

    def _update_causes(self, now: float, current: dict[str, str]) -> None:
        """One event per change of the set of active cause kinds (not of their wording)."""
        before = self._active
        if current.keys() != before.keys():
            what = self._describe(current)
            if current and not before:
                self._fault_since = now
                self._neutral(f"failsafe: {what} → neutral PWM")
                self.failsafes.append(what)
                if getattr(self.navigator, "memory", None) is not None:
                    self.navigator.reset()  # where the vehicle went meanwhile is unknown
                    self._event("warning", "survey memory reset after the failsafe")
            elif current:
                cleared = [k for k in before if k not in current]
                if any(k not in before for k in current):
                    self.failsafes.append(what)
                gone = f" (cleared: {', '.join(cleared)})" if cleared else ""
                self._neutral(f"failsafe now: {what}{gone}")
            else:
                self._event("info", f"recovered from: {self._describe(before)}")
        self._active = current

    def _tick(self, tick, now, frame, status, causes) -> tuple[str, str] | None:
        """One control tick. Returns the (kind, message) of a Navigator / link error, if any.

        The Navigator runs unless a cause other than its own or the link's is active (a
        tick is how those recover)."""
        cfg = self.config
        action: Action | None = None
        ir = None
        rgb = None
        error = None
        t_start = time.monotonic()
        if frame is not None and not causes:
            try:
                rgb = conform_frame(frame[1], *self.frame_size, cfg.resize)
                extra = {} if self.sonar is None else {"sonar_m": self.sonar.read()}
                action = self.navigator.act(
                    rgb, attitude=reported_attitude(status.attitude), **extra
                )
                if not isinstance(action, Action):
                    raise UivnavError(f"navigator returned {action!r}, not an Action")
                ir = getattr(self.navigator, "last_ir", None)
            except Exception as exc:  # any navigator failure must end in neutral
                error = ("navigator", f"navigator error: {type(exc).__name__}: {exc}")
                self._neutral_quiet()
                action = None
        if action is not None:
            try:
                pwm = self._send_action(action)
                state = "dry-run" if cfg.dry_run else "running"
            except Exception as exc:  # a broken link is a failsafe, not a crash
                error = ("vehicle link", f"vehicle link error: {type(exc).__name__}: {exc}")
                self._neutral_quiet()
                pwm, state = PwmCommand.neutral(), "failsafe"
        else:
            pwm = PwmCommand.neutral()
            state = "failsafe"
        frame_age = None if frame is None else now - frame[0]
        hb_age = status.heartbeat_age_s
        record = TickRecord(
            tick=tick,
            t=now - self._t0,
            state=state,
            yaw_class=None if action is None else action.yaw_class,
            pitch_class=None if action is None else action.pitch_class,
            pwm=pwm.as_dict(),
            frame_age_s=frame_age,
            heartbeat_age_s=hb_age if math.isfinite(hb_age) else None,
            armed=status.armed,
            mode=status.mode,
            attitude=status.attitude,
            latency_s=time.monotonic() - t_start,
            memory=memory_state(self.navigator),
            surge=None if action is None else float(action.surge),
            shield=shield_status(self.navigator),
        )
        for obs in self.observers:
            obs.on_tick(record, rgb, ir)
        return error

    # --- helpers --------------------------------------------------------------------------
    def _read(self) -> tuple[tuple[float, np.ndarray] | None, str | None]:
        try:
            return self.source.read(), None
        except Exception as exc:  # a broken camera is a failsafe, not a crash
            return None, f"frame source error: {exc}"

    def _causes(self, now: float, frame, status, source_fault: str | None) -> dict[str, str]:
        """Every active failsafe cause this poll, by kind (a stale frame hides nothing)."""
        cfg = self.config
        causes: dict[str, str] = {}
        if source_fault:
            causes["frame source"] = source_fault
        elif frame is None:
            causes["camera"] = "no camera frame"
        elif now - frame[0] > cfg.frame_timeout_s:
            causes["camera"] = (
                f"camera frame is {now - frame[0]:.2f} s old (timeout {cfg.frame_timeout_s:g} s)"
            )
        if not cfg.dry_run and status.heartbeat_age_s > cfg.heartbeat_timeout_s:
            moved = [w for w in status.link_warnings if "not followed" in w]
            causes["heartbeat"] = (
                f"vehicle heartbeat lost ({status.heartbeat_age_s:.1f} s, "
                f"timeout {cfg.heartbeat_timeout_s:g} s)" + "".join(f"; {w}" for w in moved)
            )
        if not cfg.dry_run and status.foreign_rc:
            causes["foreign RC"] = status.foreign_rc
        return causes

    def _warn_link(self, status) -> None:
        """One warning event for each new standing fact about the link or the camera."""
        for what, warnings in (("link", status.link_warnings), ("camera", self.source.warnings)):
            for warning in warnings:
                if warning not in self._link_warned:
                    self._link_warned.add(warning)
                    self._event("warning", f"{what}: {warning}")

    def _send_action(self, action: Action) -> PwmCommand:
        cfg = self.config
        if cfg.dry_run:
            pwm = action_to_pwm(action, cfg.pwm)
        else:
            pwm = self.vehicle.send_action(action, cfg.pwm, cfg.period_s)
        self.sent.append((time.monotonic(), pwm))
        return pwm

    def _send(self, pwm: PwmCommand) -> None:
        self.sent.append((time.monotonic(), pwm))
        if not self.config.dry_run:
            self.vehicle.send_pwm(pwm)

    def _neutral(self, message: str) -> None:
        self._event("warning", message)
        self._neutral_quiet()

    def _neutral_quiet(self) -> None:
        try:
            self._send(PwmCommand.neutral())
        except Exception as exc:  # keep going: disarm and release still follow
            log.error("sending neutral PWM failed: %s", exc)

    def _disarm(self) -> None:
        if self.config.dry_run:
            return
        try:
            self.vehicle.disarm()
            self._event("info", "disarmed")
        except Exception as exc:
            self._event("error", f"disarm failed: {exc}")

    def _grace_then_disarm(self) -> None:
        try:
            time.sleep(self.config.grace_s)
        except KeyboardInterrupt:
            self._event("warning", "second Ctrl-C: disarming now")
        self._disarm()

    def _install_sigterm(self):
        """Our own SIGTERM and SIGINT handlers while the loop runs (in the main thread): Ctrl-C
        stops the loop even when a library (rclpy, a test runner) has replaced Python's default
        SIGINT handler. Returns the handlers to restore."""
        if threading.current_thread() is not threading.main_thread():
            return None

        def handler(signum, frame):
            self.request_stop("SIGTERM" if signum == signal.SIGTERM else "interrupted")

        return {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}

    def _event(self, level: str, message: str) -> None:
        # observers (the status line, the recording) are where events show; the log repeats
        # them only when nobody observes, so a terminal never prints one twice
        log.log(logging.DEBUG if self.observers else _LEVELS.get(level, logging.INFO), message)
        for obs in self.observers:
            obs.on_event(level, message)


# --- the `uivnav deploy` entry point ---------------------------------------------------------

NAVIGATORS = ("default", "hold")


@dataclass(frozen=True)
class DeployConfig:
    """``uivnav deploy``: frame source and vehicle specs, navigator, recording, loop settings."""

    # sim:HOST:PORT | folder:DIR | blueos[:PORT] | ros2:/topic | device index | video file |
    # stream URL
    source: str
    # mavlink:CONNECTION (BlueOS: mavlink:udpin:0.0.0.0:14550; serial:
    # mavlink:/dev/ttyACM0[,BAUD]) or dry-run
    vehicle: str = "dry-run"
    # default: the shipped Navigator; hold: constant straight-and-level, for testing the link
    # only (it does not navigate)
    navigator: str = "default"
    record: str | None = None  # MCAP recording of IR, actions, PWM
    record_camera: bool = True  # record the RGB frames too (--no-camera-record: IR only)
    status_line: bool = True  # a status line per tick on stderr
    connect_timeout_s: float = 10.0  # heartbeat wait, s
    loop: LoopConfig = field(default_factory=LoopConfig)
    sonar: str | None = None  # udp:HOST:PORT or serial:DEVICE[:BAUD] (uivnav.deploy.ping)
    # a file holding the MAVLink 2 signing passphrase (as given to MAVProxy's `signing setup`);
    # the link is then signed both ways and unsigned packets are refused
    signing_key: str | None = None
    vehicle_system: int = 1  # the vehicle's MAVLink system id (ArduSub SYSID_THISMAV)
    # firmware: each action in ArduSub's terms (yaw a rate closed on ATTITUDE, pitch by
    # FRAME_CONFIG; docs/deployment.md); pwm: the paper's PWM law held for the period
    law: str = "firmware"

    def __post_init__(self) -> None:
        if self.sonar is not None:
            from uivnav.deploy.ping import PingConfig

            PingConfig(self.sonar)
        if self.navigator not in NAVIGATORS:
            raise UivnavError(f"navigator must be one of {NAVIGATORS}, got {self.navigator!r}")
        if not (self.vehicle == "dry-run" or self.vehicle.startswith("mavlink:")):
            raise UivnavError(
                f"vehicle {self.vehicle!r} must be 'dry-run' or 'mavlink:CONNECTION' "
                "(e.g. mavlink:udpin:0.0.0.0:14550)"
            )
        if self.vehicle == "dry-run" and self.signing_key is not None:
            raise UivnavError("signing_key needs a mavlink: vehicle (a dry run has no link)")
        make_vehicle(self)  # checks the connection, the system id and the key's form


def make_vehicle(cfg: DeployConfig):
    """``dry-run`` → :class:`DryRunVehicle`; ``mavlink:CONN`` → an ArduSub driver."""
    from uivnav.deploy.mavlink import MavlinkConfig, MavlinkVehicle
    from uivnav.deploy.vehicle import DryRunVehicle

    if cfg.vehicle == "dry-run":
        return DryRunVehicle(mode=cfg.loop.mode or "ALT_HOLD")
    return MavlinkVehicle(
        MavlinkConfig(
            connection=cfg.vehicle[len("mavlink:") :],
            connect_timeout_s=cfg.connect_timeout_s,
            vehicle_system=cfg.vehicle_system,
            signing_key=cfg.signing_key,
            law=cfg.law,
        )
    )


def make_navigator(name: str, loop: LoopConfig | None = None):
    """``default``: the shipped Navigator with its survey memory (dead-reckoning one control
    period of ``loop`` at the nominal cruise speed a tick, keeping to its ``survey_box_m`` when
    given) and safety layer (its ``depth_factor`` when given); ``hold``: :class:`HoldNavigator`
    (testing only)."""
    if name == "hold":
        return HoldNavigator()
    if name == "default":
        try:
            from uivnav.policy.navigator import Navigator
        except ImportError as exc:
            raise UivnavError(f"the Navigator is not available ({exc})") from None
        from uivnav.perception.memory import CRUISE_MPS, MemoryConfig, SurveyMemory
        from uivnav.policy.shield import Shield, ShieldConfig

        loop = loop or LoopConfig()
        period_s = loop.period_s
        memory = SurveyMemory(
            MemoryConfig(
                step_m=CRUISE_MPS * period_s, period_s=period_s, survey_box_m=loop.survey_box_m
            )
        )
        factor = {} if loop.depth_factor is None else {"depth_factor": loop.depth_factor}
        # the shield dead-reckons its remembered points by the same step as the memory
        shield = Shield.for_period(ShieldConfig(**factor), period_s, CRUISE_MPS)
        return Navigator.default(memory=memory, shield=shield)
    raise UivnavError(f"navigator must be one of {NAVIGATORS}, got {name!r}")


def deploy(cfg: DeployConfig) -> RunSummary:
    """Build source, navigator, vehicle and recorder from ``cfg`` and run the loop."""
    from contextlib import ExitStack

    from uivnav.deploy.recording import Recorder
    from uivnav.deploy.sources import make_source

    source = make_source(cfg.source, fps=cfg.loop.rate_hz)
    vehicle = make_vehicle(cfg)
    navigator = make_navigator(cfg.navigator, cfg.loop)
    with ExitStack() as stack:
        observers: list = [StatusLine()] if cfg.status_line else []
        if cfg.record:
            rec = stack.enter_context(Recorder(cfg.record, record_camera=cfg.record_camera))
            observers.append(RecorderObserver(rec))
        sonar = None
        if cfg.sonar is not None:
            from uivnav.deploy.ping import PingConfig, PingSonar

            sonar = stack.enter_context(PingSonar(PingConfig(cfg.sonar)))
        return DeployLoop(source, navigator, vehicle, cfg.loop, observers, sonar).run()
