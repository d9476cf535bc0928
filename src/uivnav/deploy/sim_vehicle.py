"""A simulated BlueROV2 that speaks ArduSub's MAVLink, for running the deploy loop end to end.

``uivnav sim-vehicle`` plays the autopilot side with pymavlink (so both ends use the real
protocol library) and moves the simulated vehicle of :mod:`uivnav.sim.vehicle`:

- HEARTBEAT at 1 Hz (MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA, ArduSub's base_mode
  flags — 81 disarmed, 209 armed —, ``custom_mode`` = ArduSub mode number, starting in
  MANUAL; MAV_STATE_CRITICAL while a failsafe holds or before ``prearm_s``);
  MAV_CMD_COMPONENT_ARM_DISARM and MAV_CMD_DO_SET_MODE (and SET_MODE, SURFTRAK = 21 included)
  are obeyed and acknowledged with COMMAND_ACK — ALT_HOLD, SURFTRAK and arming refused, with
  ArduSub's STATUSTEXT, for ``prearm_s`` after boot.
- RC_CHANNELS_OVERRIDE from the ground station whose system id is SYSID_MYGCS (255, as
  ArduSub accepts control only from its GCS) on ArduSub's channels
  (:data:`~uivnav.deploy.mavlink.ARDUSUB_CHANNELS`): 65535 leaves a channel as is, 0 releases
  it (no RC here: it reads neutral), other values are clamped to 1100–1900 µs; the last sender
  wins, as on ArduSub, so a second ground station with the same id is obeyed too. An override
  older than ``override_time_s`` (RC_OVERRIDE_TIME) lapses to neutral; without any for
  ``pilot_timeout_s`` "Lost manual control" is sent and, with ``pilot_failsafe`` disarm
  (FS_PILOT_INPUT 2, ArduSub's default), the vehicle disarms; without a ground-station
  HEARTBEAT for ``gcs_timeout_s`` (FS_GCS) it disarms too.
- While armed the channels are read with ArduSub's ALT_HOLD laws (:mod:`uivnav.deploy.ardusub`):
  yaw as a rate, pitch as a lean-angle setpoint on the Heavy ``frame`` (followed with a 0.5 s
  time constant) and not at all on the standard one, heave as a climb rate, and the surge
  command flies at ``speed_mps · c / surge_command`` (0 stops: the yaw then turns the vehicle
  in place), reached at most at ``surge_accel_mps2``; the yaw rate is capped at
  ``max_yaw_rate_dps`` (:class:`~uivnav.sim.vehicle.VehicleConfig`). The motion is integrated
  at ``physics_hz`` with the benchmark's collision sweep (:func:`uivnav.sim.vehicle.step`);
  roll and lateral are not simulated and the emulator never flies backwards.

Telemetry goes out from a :class:`TelemetryScheduler` only when asked for, as on ArduSub
before mid-2024: SET_MESSAGE_INTERVAL per message (−1 stops, 0 restores the default) and
REQUEST_DATA_STREAM per group; with ``stream_defaults`` from boot at ArduSub's default stream
rates (its SRn_* groups, ArduPilot's ``GCS_MAVLink_Parameters.cpp``: RAW_SENS 2 Hz, EXT_STAT
2, RC_CHAN 2, POSITION 3, EXTRA1 10, EXTRA2 10), reported as the SR0_* parameters. Positions
are sent only with ``position_source``. New sensors join with :meth:`SimVehicle.add_stream`:

- SYS_STATUS (EXT_STAT) with the battery of :class:`BatteryConfig`: voltage (mV), current (cA)
  and remaining (%), drained by the thrusters;
- RC_CHANNELS (the RC input in effect, overrides included) and SERVO_OUTPUT_RAW (the six
  thrusters of ArduSub's vectored frame, FRAME_CONFIG 1, mixed from those inputs; 1500 µs while
  disarmed) (RC_CHAN);
- GLOBAL_POSITION_INT (flat earth around ``origin_lat_deg``/``origin_lon_deg``) and
  LOCAL_POSITION_NED (origin at the surface above the site's south-west corner) (POSITION);
- ATTITUDE (EXTRA1), VFR_HUD (EXTRA2: speed, heading, throttle, altitude = −depth, climb);
- SCALED_PRESSURE (RAW_SENS): absolute pressure at the vehicle's depth, 1013.25 hPa plus
  ρ·g·depth with ρ = 1000 kg/m³ × ``specific_gravity`` (BARO_SPEC_GRAV), water at 15 °C;
- STATUSTEXT on events (arming, disarming, lost manual control, a parameter list request).

PARAM_REQUEST_LIST is answered with every entry of :meth:`SimVehicle.parameters` (a small
ArduSub-like set, each one a value the emulator really uses) as PARAM_VALUE with count and
index, PARAM_REQUEST_READ by name or index with the one asked for.

Camera frames are rendered by :class:`uivnav.sim.render.Renderer` at ``camera_fps`` and served
over HTTP on 127.0.0.1 (read by :class:`uivnav.deploy.sources.SimFrameSource`):
``GET /info`` (JSON: camera size, site, time scale), ``GET /frame?after=SEQ`` (the newest
frame as PNG with headers ``X-Frame-Seq`` and ``X-Sim-Time``, or 204 when nothing newer than
SEQ exists), ``GET /state`` (JSON pose, armed, mode, battery, metrics so far). Every thread
(MAVLink, camera, HTTP, and any a new sensor adds with :meth:`SimVehicle.spawn`) records its
failure in :attr:`SimVehicle.failure`, and ``uivnav sim-vehicle`` stops with that error.

With ``sonar`` (``udpin:HOST:PORT``) the simulated forward sonar (:mod:`uivnav.sim.sonar`,
a new ping every ``1/rate_hz`` s of sim time at the current pose) is served over the Ping
protocol on UDP (:class:`uivnav.deploy.ping.PingServer`; ``deploy --sonar udp:HOST:PORT`` reads
it with the real reader).

``time_scale`` runs simulated time faster than the wall clock (run the deploy loop at
``time_scale ×`` its rate to keep one command per control period). The trajectory (one row
per physics tick) and the metrics of :class:`uivnav.sim.metrics.MetricsAccumulator` (fed one
aggregated step per control period, as the benchmark does) are written by :meth:`save`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import numpy as np

from uivnav.actions import HOLD
from uivnav.deploy.ardusub import FRAMES, ArduSubParams
from uivnav.deploy.mavlink import (
    ARDUSUB_CHANNELS,
    CHANNEL_IGNORE,
    CHANNEL_RELEASE,
    open_link,
    parse_link,
)
from uivnav.deploy.pwm import PWM_HARD_MAX, PWM_HARD_MIN, PWM_NEUTRAL, PwmConfig, pwm_to_command
from uivnav.errors import UivnavError, require_seed
from uivnav.sim.camera import CameraConfig
from uivnav.sim.metrics import MetricsAccumulator
from uivnav.sim.vehicle import Pose, StepResult, VehicleConfig, start_pose, step
from uivnav.sim.world import SiteMap

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6_378_137.0
MODE_MANUAL = 19  # ArduSub custom_mode numbers (pymavlink's mode_mapping_sub)
MODE_ALT_HOLD = 2
GUIDED_MODES = (3, 4, 7, 16)  # AUTO, GUIDED, CIRCLE, POSHOLD
MODE_SURFTRAK = 21  # ArduSub's SURFTRAK (altitude over the seabed), not in pymavlink's table
SYSID = 1  # SYSID_THISMAV
SURFACE_HPA = 1013.25
GRAVITY = 9.80665
WATER_TEMP_CDEG = 1500
VECTORED_FRAME = (
    # ArduSub SUB_FRAME_VECTORED (AP_Motors6DOF): factors of roll, pitch, yaw, throttle,
    # forward, lateral for motors 1..6 (the frame cannot pitch: the pitch column is zero)
    (0, 0, 1, 0, -1, 1),
    (0, 0, -1, 0, -1, -1),
    (0, 0, -1, 0, 1, 1),
    (0, 0, 1, 0, 1, -1),
    (1, 0, 0, -1, 0, 0),
    (-1, 0, 0, -1, 0, 0),
)
_MIXER_AXES = ("roll", "pitch", "yaw", "heave", "surge", "lateral")
PILOT_FAILSAFES = {"warn": 1, "disarm": 2}  # FS_PILOT_INPUT values
LEAN_TIME_CONSTANT_S = 0.5  # how fast the Heavy frame's pitch follows its lean setpoint
_DATA_STREAM_GROUPS = {  # MAV_DATA_STREAM ids → the StreamRates group they set
    0: "all",
    1: "raw_sens",
    2: "ext_stat",
    3: "rc_chan",
    6: "position",
    10: "extra1",
    11: "extra2",
}


@dataclass(frozen=True)
class StreamRates:
    """Telemetry rates (Hz, 0 = off) of ArduSub's stream groups; defaults are ArduSub's."""

    raw_sens: float = 2.0  # SCALED_PRESSURE
    ext_stat: float = 2.0  # SYS_STATUS
    rc_chan: float = 2.0  # RC_CHANNELS, SERVO_OUTPUT_RAW
    position: float = 3.0  # GLOBAL_POSITION_INT, LOCAL_POSITION_NED
    extra1: float = 10.0  # ATTITUDE
    extra2: float = 10.0  # VFR_HUD

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 50):
                raise UivnavError(f"stream rate {f.name} must be in [0, 50] Hz, got {v!r}")


@dataclass(frozen=True)
class BatteryConfig:
    """A BlueROV2 4S Li-ion pack (14.8 V nominal, 18 Ah), a rough model: voltage falls linearly
    with the charge used and with ``resistance_ohm`` × current; the current is ``idle_a`` plus,
    per thruster, ``thruster_max_a`` × |output|^1.5 (output −1..1 of its 1100–1900 µs range)."""

    capacity_mah: float = 18000.0  # pack capacity, mAh
    full_v: float = 16.8  # voltage when full, V
    empty_v: float = 13.6  # voltage when empty, V
    resistance_ohm: float = 0.03  # internal resistance, Ω
    idle_a: float = 1.0  # current with the thrusters idle, A
    thruster_max_a: float = 15.0  # current of one thruster at full output, A

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and 0 <= v < 1e6):
                raise UivnavError(f"battery {f.name} must be in [0, 1e6), got {v!r}")
        if not 0 < self.empty_v < self.full_v or not self.capacity_mah > 0:
            raise UivnavError(
                f"battery needs 0 < empty_v < full_v and capacity_mah > 0, got {self.empty_v!r}, "
                f"{self.full_v!r}, {self.capacity_mah!r}"
            )


@dataclass(frozen=True)
class SimVehicleConfig:
    """The emulator's link, clocks and the simulated vehicle / camera (defaults run)."""

    # MAVLink endpoint: udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT
    connection: str = "udpout:127.0.0.1:14550"
    frame_host: str = "127.0.0.1"  # address the HTTP camera listens on
    frame_port: int = 8090  # HTTP camera port (0: any free)
    time_scale: float = 1.0  # sim seconds per wall second
    physics_hz: float = 50.0  # physics steps per sim second
    camera_fps: float = 5.0  # camera frames per sim second
    rates: StreamRates = field(default_factory=StreamRates)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    pilot_timeout_s: float = 3.0  # no RC override for this long → neutral, s
    gcs_sysid: int = 255  # MAVLink system id of the ground station it obeys
    specific_gravity: float = 1.024  # water specific gravity (1.024: sea water)
    # the simulated vehicle; its frame: standard (FRAME_CONFIG 1, vectored: cannot pitch, as
    # ArduSub's default) or heavy (FRAME_CONFIG 2, vectored_6dof)
    vehicle: VehicleConfig = field(default_factory=lambda: VehicleConfig(frame="standard"))
    pwm: PwmConfig = field(default_factory=PwmConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    water: str = "coastal_1C"  # water type preset
    seed: int = 0  # scene and sensor-noise seed
    origin_lat_deg: float = 0.0  # GPS latitude of the site origin, deg
    origin_lon_deg: float = 0.0  # GPS longitude of the site origin, deg
    sonar: str | None = None  # udpin:HOST:PORT: serve the simulated forward sonar (Ping protocol)
    # a file with the MAVLink 2 signing passphrase: sign everything, refuse unsigned packets
    signing_key: str | None = None
    # stream telemetry from boot at the SR0_* rates (ArduSub from mid-2024); off: like the
    # Sub-4.5 firmware, nothing but HEARTBEAT until SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM
    stream_defaults: bool = False
    # refuse ALT_HOLD and arming for this long after boot ("need alt estimate", "PreArm:
    # Battery 1 unhealthy", as ArduSub does until its estimates and sensors settle), s
    prearm_s: float = 0.0
    # a position source (GPS, DVL): GLOBAL_POSITION_INT and LOCAL_POSITION_NED are sent only
    # with one, as on ArduSub (a standard BlueROV2 has none)
    position_source: bool = False
    override_time_s: float = 3.0  # RC_OVERRIDE_TIME: an override older than this lapses, s
    # FS_PILOT_INPUT after pilot_timeout_s without pilot input: disarm (ArduSub's default 2)
    # or warn (1: neutral inputs and a warning)
    pilot_failsafe: str = "disarm"
    gcs_timeout_s: float = 5.0  # FS_GCS_TIMEOUT: no GCS heartbeat this long → disarm, s

    def __post_init__(self) -> None:
        parse_link(self.connection, kinds=("udpout", "udpin", "tcpin"))
        if self.sonar is not None:
            from uivnav.deploy.ping import parse_spec

            parse_spec(self.sonar, ("udpin",))
        if not 0 <= int(self.frame_port) < 65536:
            raise UivnavError(f"frame_port must be 0..65535 (0: any free), got {self.frame_port}")
        for name, hi in (("time_scale", 100), ("physics_hz", 1000), ("camera_fps", 100)):
            v = getattr(self, name)
            if not 0 < v <= hi:
                raise UivnavError(f"sim-vehicle {name} must be in (0, {hi}], got {v!r}")
        if self.pilot_failsafe not in PILOT_FAILSAFES:
            raise UivnavError(
                f"pilot_failsafe must be one of {tuple(PILOT_FAILSAFES)}, got "
                f"{self.pilot_failsafe!r}"
            )
        for name in ("override_time_s", "gcs_timeout_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not 0 < value <= 600:
                raise UivnavError(f"{name} must be in (0, 600] s, got {value!r}")
        if isinstance(self.prearm_s, bool) or not 0 <= self.prearm_s <= 600:
            raise UivnavError(f"prearm_s must be in [0, 600] s, got {self.prearm_s!r}")
        if not 0 < self.pilot_timeout_s <= 60:
            raise UivnavError(f"pilot_timeout_s must be in (0, 60], got {self.pilot_timeout_s!r}")
        if not 1 <= self.gcs_sysid <= 255:
            raise UivnavError(f"gcs_sysid must be 1..255, got {self.gcs_sysid!r}")
        if not 0.9 <= self.specific_gravity <= 1.1:
            raise UivnavError(
                f"specific_gravity must be in [0.9, 1.1], got {self.specific_gravity!r}"
            )
        for name, hi in (("origin_lat_deg", 90), ("origin_lon_deg", 180)):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int | float) and -hi <= v <= hi):
                raise UivnavError(f"{name} must be a number in [-{hi}, {hi}] degrees, got {v!r}")
        require_seed(self.seed)
        if self.pwm.surge_command == 0:
            raise UivnavError("the sim-vehicle needs a non-zero PWM surge_command to scale speed")


def ned_yaw(heading: float) -> float:
    """Our CCW-from-east heading ψ → MAVLink yaw (clockwise from north), in (−π, π]."""
    yaw = math.pi / 2 - heading
    return math.atan2(math.sin(yaw), math.cos(yaw))


def water_pressure_hpa(depth_m: float, specific_gravity: float) -> float:
    """Absolute pressure (hPa) at ``depth_m`` below the surface."""
    return SURFACE_HPA + specific_gravity * 1000.0 * GRAVITY * max(0.0, depth_m) / 100.0


def vectored_outputs(channels: list[int]) -> list[float]:
    """Thruster outputs (−1..1) of ArduSub's vectored frame for RC inputs chan1..chan8."""
    x = [
        max(-1.0, min(1.0, (channels[ARDUSUB_CHANNELS[a] - 1] - PWM_NEUTRAL) / 400.0))
        for a in _MIXER_AXES
    ]
    out = [sum(f * v for f, v in zip(row, x, strict=True)) for row in VECTORED_FRAME]
    scale = max(1.0, *(abs(o) for o in out))  # keep the mix's proportions, as ArduSub does
    return [o / scale for o in out]


class TelemetryScheduler:
    """MAVLink streams, each sent at its own rate from the emulator's MAVLink thread.

    Each stream keeps its default rate (what a SET_MESSAGE_INTERVAL of 0 restores) and its
    ArduPilot stream group (what REQUEST_DATA_STREAM sets); ``rates`` lists the ones on."""

    def __init__(self) -> None:
        self._streams: dict[str, list] = {}  # name → [hz, send, next_t, default_hz, group]

    def add(
        self, name: str, hz: float, send: Callable[[], None], group: str = "", on: bool = True
    ) -> None:
        """Send ``send()`` every ``1/hz`` s (``hz`` 0: never); ``on=False``: not until asked."""
        self._check(name, hz)
        self._streams[name] = [hz if on else 0.0, send, 0.0, hz, group]

    def set_rate(self, name: str, hz: float | None) -> bool:
        """Stream ``name`` at ``hz`` (0 off, None its default); False for an unknown stream."""
        stream = self._streams.get(name)
        if stream is None:
            return False
        hz = stream[3] if hz is None else hz
        self._check(name, hz)
        stream[0] = hz
        return True

    def set_group(self, group: str, hz: float) -> None:
        """Every stream of ``group`` (every stream but the heartbeat for ``all``) at ``hz``."""
        for name, stream in self._streams.items():
            if stream[4] and (group in ("all", stream[4])):
                self.set_rate(name, hz)

    @property
    def rates(self) -> dict[str, float]:
        return {name: float(st[0]) for name, st in self._streams.items() if st[0] > 0}

    def run(self, now: float) -> None:
        """Send every stream that is due (a late one is not sent twice to catch up)."""
        for stream in self._streams.values():
            if stream[0] > 0 and now >= stream[2]:
                stream[1]()
                period = 1.0 / stream[0]
                late = now - stream[2] > period  # just (re)started, or the thread stalled
                stream[2] = now + period if late else stream[2] + period

    @staticmethod
    def _check(name: str, hz) -> None:
        if isinstance(hz, bool) or not (isinstance(hz, (int, float)) and 0 <= hz <= 1000):
            raise UivnavError(f"stream {name} rate must be in [0, 1000] Hz, got {hz!r}")


class SimVehicle:
    """The emulator. ``with SimVehicle(site, cfg) as sim: ...`` or ``start()`` / ``stop()``."""

    def __init__(self, site: SiteMap, config: SimVehicleConfig | None = None) -> None:
        from uivnav.sim.render import Renderer

        self.site = site
        self.config = cfg = config or SimVehicleConfig()
        self.renderer = Renderer(site, cfg.camera, water=cfg.water, seed=cfg.seed)
        self._rng = np.random.default_rng(cfg.seed)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._http: ThreadingHTTPServer | None = None
        self._conn = None
        self.pose: Pose = start_pose(site)
        self.armed = False
        self.custom_mode = MODE_MANUAL
        self.channels = [PWM_NEUTRAL] * 8
        self._last_override = -math.inf
        self.pilot_lost = False
        self.link_cut = False
        self.sim_time = 0.0
        self.velocity = (0.0, 0.0, 0.0)  # north, east, down m/s
        self.surge_speed = 0.0  # forward speed (m/s), ramped at vehicle.surge_accel_mps2
        self._sonar_server = None
        self._sonar = None
        self._sonar_last: tuple[float, float | None] = (-math.inf, None)
        if cfg.sonar is not None:
            from uivnav.sim.sonar import Sonar

            self._sonar = Sonar(site, rng=np.random.default_rng(cfg.seed + 1))
        self.body_rates = (0.0, 0.0)  # pitch, yaw rate (MAVLink frame) rad/s
        self.battery_used_mah = 0.0
        self.battery_current_a = cfg.battery.idle_a
        self.trajectory: list[dict] = []
        self.metrics = MetricsAccumulator(site, cfg.camera)
        self.metrics.look(self.pose)
        self._period_path: list[np.ndarray] = []
        self._period_t = 0.0
        self._period_events = [False, False]
        self._frame: tuple[int, float, np.ndarray] | None = None
        self._png: tuple[int, bytes] | None = None
        self._param_queue: list[int] = []
        self._link_warning = ""
        self.gcs_seen = False
        self._gcs_heartbeat_at = -math.inf
        self._armed_at = -math.inf
        self.failsafe = ""  # the last failsafe that disarmed ("pilot input", "GCS")
        self.firmware = ArduSubParams(
            FRAME_CONFIG=float(FRAMES[cfg.vehicle.frame]), SIM_SPEEDUP=float(cfg.time_scale)
        )
        self.overrides_received = 0  # RC_CHANNELS_OVERRIDE packets obeyed
        self.failure: str | None = None
        self.telemetry = TelemetryScheduler()
        r = cfg.rates
        self.telemetry.add("HEARTBEAT", 1.0, self._send_heartbeat)
        self.add_stream("SYS_STATUS", r.ext_stat, self._send_sys_status, "ext_stat")
        self.add_stream("RC_CHANNELS", r.rc_chan, self._send_rc_channels, "rc_chan")
        self.add_stream("SERVO_OUTPUT_RAW", r.rc_chan, self._send_servo_output, "rc_chan")
        if cfg.position_source:
            self.add_stream(
                "GLOBAL_POSITION_INT", r.position, self._send_global_position, "position"
            )
            self.add_stream("LOCAL_POSITION_NED", r.position, self._send_local_position, "position")
        self.add_stream("ATTITUDE", r.extra1, self._send_attitude, "extra1")
        self.add_stream("VFR_HUD", r.extra2, self._send_vfr_hud, "extra2")
        self.add_stream("SCALED_PRESSURE", r.raw_sens, self._send_scaled_pressure, "raw_sens")

    # --- lifecycle ------------------------------------------------------------------------
    def start(self) -> SimVehicle:
        cfg = self.config
        from uivnav.deploy.link_guard import load_signing_key, sign

        key = None if cfg.signing_key is None else load_signing_key(cfg.signing_key)
        self._conn = open_link(parse_link(cfg.connection), source_system=SYSID, source_component=1)
        if key is not None:
            sign(self._conn, key)
        try:
            self._render_once()  # also compiles the renderer before anyone asks for frames
            self._http = ThreadingHTTPServer((cfg.frame_host, cfg.frame_port), _handler(self))
        except OSError as exc:
            raise UivnavError(
                f"sim-vehicle cannot serve frames on {cfg.frame_host}:{cfg.frame_port}: {exc}"
            ) from None
        finally:
            if self._http is None:  # failed: the link opened above closes again
                self._conn.close()
                self._conn = None
        self._http.daemon_threads = True
        self._stop.clear()
        self.spawn(self._mavlink_loop, "MAVLink")
        self.spawn(self._render_loop, "camera")
        self.spawn(self._http.serve_forever, "frame server")
        if cfg.sonar is not None:
            from uivnav.deploy.ping import PingServer

            self._sonar_server = PingServer(cfg.sonar, self.sonar_reading).start()
        log.info("sim-vehicle: MAVLink on %s, frames on %s", cfg.connection, self.frame_url)
        return self

    def spawn(self, target: Callable[[], None], name: str) -> None:
        """Run ``target`` in a daemon thread until :meth:`stop`; an exception it raises is
        kept in :attr:`failure` (the first one) for the caller to act on."""

        def guarded() -> None:
            try:
                target()
            except Exception as exc:  # a dead thread must not go unnoticed
                log.debug("sim-vehicle %s thread failed: %s", name, exc)
                if self.failure is None:
                    self.failure = f"the {name} thread failed: {type(exc).__name__}: {exc}"

        t = threading.Thread(target=guarded, name=f"sim-{name}", daemon=True)
        t.start()
        self._threads.append(t)

    def add_stream(self, name: str, hz: float, send: Callable[[], None], group: str) -> None:
        """Add a telemetry stream of ArduPilot stream ``group`` (a :class:`StreamRates` field):
        ``send()`` (which may use :attr:`mav`) every ``1/hz`` s — from boot with
        ``stream_defaults``, else once a ground station asks for it."""
        self.telemetry.add(name, hz, send, group, on=self.config.stream_defaults)

    @property
    def mav(self):
        """pymavlink's encoder of the open link (``mav.<message>_send(...)``)."""
        return self._conn.mav

    def stop(self) -> None:
        self._stop.set()
        if self._sonar_server is not None:
            self._sonar_server.stop()
            self._sonar_server = None
        if self._http is not None:
            self._http.shutdown()
            self._http.server_close()
            self._http = None
        for t in self._threads:
            t.join(timeout=3.0)
        self._threads = []
        with self._lock:
            self._flush_period()
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> SimVehicle:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def frame_port(self) -> int:
        """The port frames are served on (the real one when the config asked for 0)."""
        return self._http.server_address[1] if self._http else self.config.frame_port

    @property
    def frame_url(self) -> str:
        return f"http://{self.config.frame_host}:{self.frame_port}"

    def cut_link(self, cut: bool = True) -> None:
        """Emulate a lost MAVLink link: send and obey nothing while ``cut`` (the camera stays
        up), to exercise the heartbeat failsafe."""
        self.link_cut = cut

    # --- results --------------------------------------------------------------------------
    def summary(self) -> dict:
        with self._lock:
            return self.metrics.summary()

    def save(self, path: str | Path) -> Path:
        """Write ``{site, config, metrics, trajectory}`` as JSON (atomically)."""
        path = Path(path)
        with self._lock:
            doc = {
                "site": self.site.name,
                "config": _jsonable(asdict(self.config)),
                "metrics": self.metrics.summary(),
                "trajectory": list(self.trajectory),
            }
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc))
        os.replace(tmp, path)
        return path

    def state(self) -> dict:
        with self._lock:
            p = self.pose
            volts, amps, remaining = self.battery()
            return {
                "t": self.sim_time,
                "pose": {"x": p.x, "y": p.y, "z": p.z, "heading": p.heading, "pitch": p.pitch},
                "armed": self.armed,
                "custom_mode": self.custom_mode,
                "channels": list(self.channels),
                "battery": {"voltage_v": volts, "current_a": amps, "remaining_pct": remaining},
                "metrics": self.metrics.summary(),
            }

    # --- parameters -----------------------------------------------------------------------
    def parameters(self) -> list[tuple[str, float, int]]:
        """(PARAM_ID, value, MAV_PARAM_TYPE) of the ArduSub-like parameter set, in index order."""
        from pymavlink import mavutil

        m = mavutil.mavlink
        i8, i16, i32, f32 = (
            m.MAV_PARAM_TYPE_INT8,
            m.MAV_PARAM_TYPE_INT16,
            m.MAV_PARAM_TYPE_INT32,
            m.MAV_PARAM_TYPE_REAL32,
        )
        cfg = self.config
        ch = ARDUSUB_CHANNELS
        params = [
            ("SYSID_THISMAV", SYSID, i16),
            ("SYSID_MYGCS", cfg.gcs_sysid, i16),
            ("FS_PILOT_INPUT", PILOT_FAILSAFES[cfg.pilot_failsafe], i8),
            ("FS_PILOT_TIMEOUT", cfg.pilot_timeout_s, f32),
            ("FS_GCS_ENABLE", 1, i8),  # disarm
            ("FS_GCS_TIMEOUT", cfg.gcs_timeout_s, f32),
            ("RC_OVERRIDE_TIME", cfg.override_time_s, f32),
            ("RCMAP_PITCH", ch["pitch"], i8),
            ("RCMAP_ROLL", ch["roll"], i8),
            ("RCMAP_THROTTLE", ch["heave"], i8),
            ("RCMAP_YAW", ch["yaw"], i8),
            ("RCMAP_FORWARD", ch["surge"], i8),
            ("RCMAP_LATERAL", ch["lateral"], i8),
            ("MOT_PWM_MIN", PWM_HARD_MIN, i16),
            ("MOT_PWM_MAX", PWM_HARD_MAX, i16),
            ("BATT_MONITOR", 4, i8),  # analog voltage and current
            ("BATT_CAPACITY", cfg.battery.capacity_mah, i32),
            ("BARO_SPEC_GRAV", cfg.specific_gravity, f32),
        ]
        for f in fields(cfg.rates):
            params.append((f"SR0_{f.name.upper()}", getattr(cfg.rates, f.name), i16))
        for name in ArduSubParams.names():  # the input laws' (FRAME_CONFIG among them)
            params.append((name, getattr(self.firmware, name), f32))
        return [(name, float(value), kind) for name, value, kind in params]

    def _send_param(self, index: int) -> None:
        params = self.parameters()
        name, value, kind = params[index]
        self._conn.mav.param_value_send(name.encode("ascii"), value, kind, len(params), index)

    # --- MAVLink + physics ----------------------------------------------------------------
    def _mavlink_loop(self) -> None:
        cfg = self.config
        dt_wall = 1.0 / cfg.physics_hz
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            elapsed, last = min(now - last, 0.5), now  # sim time follows the wall clock
            try:
                self._receive()
                if not self.link_cut:
                    self.telemetry.run(now)
                    for _ in range(min(10, len(self._param_queue))):
                        self._send_param(self._param_queue.pop(0))
            except OSError as exc:  # a transient send error; said once, not every tick
                if str(exc) != self._link_warning:
                    self._link_warning = str(exc)
                    log.warning("sim-vehicle link: %s", exc)
            if elapsed > 0:
                self._physics(elapsed * cfg.time_scale, now)
            self._stop.wait(max(0.0, dt_wall - (time.monotonic() - now)))

    def _receive(self) -> None:
        for _ in range(200):
            msg = self._conn.recv_match(blocking=False)
            if msg is None:
                return
            if not self.link_cut:
                self._handle(msg)

    def _handle(self, msg) -> None:
        from pymavlink import mavutil

        m = mavutil.mavlink
        kind = msg.get_type()
        ours = getattr(msg, "target_system", 0) in (0, SYSID)
        if kind == "HEARTBEAT" and msg.get_srcSystem() == self.config.gcs_sysid:
            self.gcs_seen = True  # ArduSub's GCS failsafe watches its own GCS only
            self._gcs_heartbeat_at = time.monotonic()
        elif kind == "COMMAND_LONG" and ours:
            result = m.MAV_RESULT_UNSUPPORTED
            if msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
                result = self._arm_command(msg.param1 >= 0.5)
            elif msg.command == m.MAV_CMD_DO_SET_MODE:
                result = self._set_mode(int(msg.param2))
            elif msg.command == m.MAV_CMD_SET_MESSAGE_INTERVAL:
                result = self._set_interval(int(msg.param1), float(msg.param2))
            self._conn.mav.command_ack_send(msg.command, result)
        elif kind == "REQUEST_DATA_STREAM" and ours:
            group = _DATA_STREAM_GROUPS.get(int(msg.req_stream_id))
            if group is not None:
                hz = float(msg.req_message_rate) if msg.start_stop else 0.0
                self.telemetry.set_group(group, min(hz, 50.0))
        elif kind == "SET_MODE" and ours:
            self._set_mode(int(msg.custom_mode))
        elif kind == "PARAM_REQUEST_LIST" and ours:
            self._statustext(m.MAV_SEVERITY_INFO, "ArduSub-like uivnav sim-vehicle")
            self._param_queue = list(range(len(self.parameters())))
        elif kind == "PARAM_REQUEST_READ" and ours:
            names = [p[0] for p in self.parameters()]
            index = int(msg.param_index)
            if index < 0 and msg.param_id in names:
                index = names.index(msg.param_id)
            if 0 <= index < len(names):
                self._send_param(index)
        elif (
            kind == "RC_CHANNELS_OVERRIDE" and ours and msg.get_srcSystem() == self.config.gcs_sysid
        ):
            with self._lock:
                for i in range(8):
                    v = int(getattr(msg, f"chan{i + 1}_raw"))
                    if v == CHANNEL_IGNORE:
                        continue
                    self.channels[i] = (
                        PWM_NEUTRAL
                        if v == CHANNEL_RELEASE
                        else min(max(v, PWM_HARD_MIN), PWM_HARD_MAX)
                    )
                self._last_override = time.monotonic()
                self.pilot_lost = False
                self.overrides_received += 1

    def _statustext(self, severity: int, text: str) -> None:
        self._conn.mav.statustext_send(severity, text.encode("ascii")[:50])

    def _set_armed(self, armed: bool) -> None:
        from pymavlink import mavutil

        with self._lock:
            changed = armed != self.armed
            self.armed = armed
            if changed and armed:
                self._armed_at = time.monotonic()
                self.pilot_lost = False
            if changed and not armed:
                self._flush_period()
        if changed:
            text = "Arming motors" if armed else "Disarming motors"
            self._statustext(mavutil.mavlink.MAV_SEVERITY_INFO, text)
            self._send_heartbeat()

    def _arm_command(self, arm: bool) -> int:
        from pymavlink import mavutil

        m = mavutil.mavlink
        if arm and self.sim_time < self.config.prearm_s:
            self._statustext(m.MAV_SEVERITY_CRITICAL, "PreArm: Battery 1 unhealthy")
            return m.MAV_RESULT_FAILED
        self._set_armed(arm)
        return m.MAV_RESULT_ACCEPTED

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: −1 stops, 0 restores the default, else µs between."""
        from pymavlink import mavutil

        m = mavutil.mavlink
        kind = m.mavlink_map.get(msg_id)
        if kind is None or not math.isfinite(interval_us) or interval_us < -1:
            return m.MAV_RESULT_DENIED
        hz = None if interval_us == 0 else 0.0 if interval_us < 0 else 1e6 / interval_us
        ok = self.telemetry.set_rate(kind.msgname, None if hz is None else min(hz, 50.0))
        return m.MAV_RESULT_ACCEPTED if ok else m.MAV_RESULT_FAILED

    def _set_mode(self, number: int) -> int:
        from pymavlink import mavutil

        m = mavutil.mavlink
        if number not in mavutil.mode_mapping_sub and number != MODE_SURFTRAK:
            return m.MAV_RESULT_DENIED
        if number in (MODE_ALT_HOLD, MODE_SURFTRAK) and self.sim_time < self.config.prearm_s:
            name = "ALT_HOLD" if number == MODE_ALT_HOLD else "SURFTRAK"
            self._statustext(
                m.MAV_SEVERITY_WARNING, f"Mode change failed: {name} need alt estimate"
            )
            return m.MAV_RESULT_FAILED
        with self._lock:
            self.custom_mode = number
        self._send_heartbeat()
        return mavutil.mavlink.MAV_RESULT_ACCEPTED

    # --- telemetry ------------------------------------------------------------------------
    def _boot_ms(self) -> int:
        return int(self.sim_time * 1000) & 0xFFFFFFFF

    def _depth(self) -> float:
        return self.site.water_depth_m - self.pose.z

    def battery(self) -> tuple[float, float, float]:
        """(voltage V, current A, remaining %) of the simulated pack now."""
        b = self.config.battery
        with self._lock:
            left = max(0.0, 1.0 - self.battery_used_mah / b.capacity_mah)
            amps = self.battery_current_a
        volts = max(0.0, b.empty_v + (b.full_v - b.empty_v) * left - b.resistance_ohm * amps)
        return volts, amps, 100.0 * left

    def _send_heartbeat(self) -> None:
        from pymavlink import mavutil

        m = mavutil.mavlink
        # ArduSub's flags (GCS_MAVLink_Sub::base_mode): stabilized and manual input always,
        # guided in the autonomous modes, armed; 81 disarmed in MANUAL, as SITL sends
        base = (
            m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | m.MAV_MODE_FLAG_STABILIZE_ENABLED
            | m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        )
        if self.custom_mode in GUIDED_MODES:
            base |= m.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= m.MAV_MODE_FLAG_SAFETY_ARMED
        status = m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY
        if (self.armed and self.pilot_lost) or self.sim_time < self.config.prearm_s:
            status = m.MAV_STATE_CRITICAL  # a failsafe, or its sensors not ready yet
        self._conn.mav.heartbeat_send(
            m.MAV_TYPE_SUBMARINE, m.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.custom_mode, status
        )

    def _send_sys_status(self) -> None:
        from pymavlink import mavutil

        m = mavutil.mavlink
        sensors = (
            m.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | m.MAV_SYS_STATUS_AHRS
            | m.MAV_SYS_STATUS_SENSOR_BATTERY
        )
        volts, amps, remaining = self.battery()
        self._conn.mav.sys_status_send(
            sensors,
            sensors,
            sensors,
            0,  # load
            int(round(volts * 1000)),  # mV
            int(round(min(amps, 327.0) * 100)),  # cA
            int(round(remaining)),  # %
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _send_rc_channels(self) -> None:
        with self._lock:
            ch = list(self.channels)
        self._conn.mav.rc_channels_send(self._boot_ms(), len(ch), *ch, *[CHANNEL_IGNORE] * 10, 255)

    def _send_servo_output(self) -> None:
        with self._lock:
            ch, armed = list(self.channels), self.armed
        motors = [
            int(round(PWM_NEUTRAL + 400 * o)) if armed else PWM_NEUTRAL
            for o in vectored_outputs(ch)
        ]
        usec = int(self.sim_time * 1e6) & 0xFFFFFFFF
        self._conn.mav.servo_output_raw_send(usec, 0, *motors, 0, 0)

    def _send_attitude(self) -> None:
        with self._lock:
            p, (pitch_rate, yaw_rate) = self.pose, self.body_rates
        yaw = ned_yaw(p.heading)
        self._conn.mav.attitude_send(self._boot_ms(), 0.0, p.pitch, yaw, 0.0, pitch_rate, yaw_rate)

    def _send_local_position(self) -> None:
        with self._lock:
            p, (vn, ve, vd) = self.pose, self.velocity
            depth = self._depth()
        self._conn.mav.local_position_ned_send(self._boot_ms(), p.y, p.x, depth, vn, ve, vd)

    def _send_global_position(self) -> None:
        with self._lock:
            p, (vn, ve, vd) = self.pose, self.velocity
            depth = self._depth()
        lat0 = math.radians(self.config.origin_lat_deg)
        lat = self.config.origin_lat_deg + math.degrees(p.y / EARTH_RADIUS_M)
        lon = self.config.origin_lon_deg + math.degrees(
            p.x / (EARTH_RADIUS_M * max(1e-6, math.cos(lat0)))
        )
        hdg = int(round(math.degrees(ned_yaw(p.heading)) % 360.0 * 100)) % 36000
        alt_mm = int(round(-depth * 1000))
        cms = [int(round(max(-300.0, min(300.0, v)) * 100)) for v in (vn, ve, vd)]
        self._conn.mav.global_position_int_send(
            self._boot_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)), alt_mm, alt_mm, *cms, hdg
        )

    def _send_vfr_hud(self) -> None:
        with self._lock:
            p, (vn, ve, vd) = self.pose, self.velocity
            depth, heave = self._depth(), self.channels[ARDUSUB_CHANNELS["heave"] - 1]
        heading = int(round(math.degrees(ned_yaw(p.heading)))) % 360
        throttle = int(max(0, min(100, round(50 + 50 * (heave - PWM_NEUTRAL) / 400))))
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        self._conn.mav.vfr_hud_send(speed, math.hypot(vn, ve), heading, throttle, -depth, -vd)

    def _send_scaled_pressure(self) -> None:
        with self._lock:
            depth = self._depth()
        hpa = water_pressure_hpa(depth, self.config.specific_gravity)
        self._conn.mav.scaled_pressure_send(self._boot_ms(), hpa, 0.0, WATER_TEMP_CDEG)

    def _inputs(self, now: float) -> tuple[float, float | None, float, float]:
        """(yaw rate °/s clockwise, pitch lean setpoint ° or None where the frame cannot pitch,
        surge command, climb m/s) read from the held channels with ArduSub's laws
        (:mod:`uivnav.deploy.ardusub`); the failsafes first."""
        cfg = self.config
        if now - self._last_override > cfg.override_time_s:
            self.channels = [PWM_NEUTRAL] * 8  # RC_OVERRIDE_TIME: the override lapses
        last_input = max(self._last_override, self._armed_at)  # arming restarts the timer
        if self.armed and now - last_input > cfg.pilot_timeout_s and not self.pilot_lost:
            self.pilot_lost = True  # ArduSub's pilot-input failsafe, once per loss
            self._say_critical("Lost manual control")
            if cfg.pilot_failsafe == "disarm":
                self.failsafe = "pilot input"
                self._set_armed(False)
        if self.armed and self.gcs_seen and now - self._gcs_heartbeat_at > cfg.gcs_timeout_s:
            self._say_critical("GCS Failsafe")
            self.failsafe = "GCS"
            self._set_armed(False)
        ch, fw = self.channels, self.firmware
        return (
            fw.yaw_rate_dps(ch[ARDUSUB_CHANNELS["yaw"] - 1]),
            fw.lean_deg(ch[ARDUSUB_CHANNELS["pitch"] - 1]) if fw.can_pitch else None,
            pwm_to_command(ch[ARDUSUB_CHANNELS["surge"] - 1], "surge", cfg.pwm),
            fw.climb_mps(ch[ARDUSUB_CHANNELS["heave"] - 1]),
        )

    def _say_critical(self, text: str) -> None:
        if self._conn is not None and not self.link_cut:
            from pymavlink import mavutil

            self._statustext(mavutil.mavlink.MAV_SEVERITY_CRITICAL, text)

    def _physics(self, dt: float, now: float) -> None:
        cfg = self.config
        vc = cfg.vehicle
        with self._lock:
            yaw_rate, lean_deg, surge_c, climb = self._inputs(now)
            p = self.pose
            self.sim_time += dt
            if self.armed:
                rate = float(np.clip(yaw_rate, -vc.max_yaw_rate_dps, vc.max_yaw_rate_dps))
                heading = (p.heading - math.radians(rate) * dt) % (2 * math.pi)  # clockwise
                lim = math.radians(vc.max_pitch_deg)
                pitch = 0.0  # the standard frame stays level
                if lean_deg is not None:  # the attitude controller follows the setpoint
                    setpoint = float(np.clip(math.radians(lean_deg), -lim, lim))
                    pitch = p.pitch + (setpoint - p.pitch) * min(1.0, dt / LEAN_TIME_CONSTANT_S)
                target = min(5.0, max(0.0, vc.speed_mps * surge_c / cfg.pwm.surge_command))
                dv = vc.surge_accel_mps2 * dt  # the surge-acceleration limit: no instant stop
                speed = self.surge_speed = float(
                    np.clip(target, self.surge_speed - dv, self.surge_speed + dv)
                )
                # the path: surge along the body axis plus heave, swept as one straight move
                forward, up = speed * math.cos(pitch), speed * math.sin(pitch) + climb
                path_speed = math.hypot(forward, up)
                if path_speed > 1e-6:
                    path = Pose(p.x, p.y, p.z, heading, math.atan2(up, forward))
                    moved = replace(
                        vc, speed_mps=path_speed, period_s=dt, max_pitch_deg=80.0, frame="heavy"
                    )  # the path's sweep; the body's pitch is set after
                    res = step(self.site, path, HOLD, moved)
                    res = replace(res, pose=replace(res.pose, pitch=pitch))
                else:
                    xyz = np.array([[p.x, p.y, p.z]])
                    res = StepResult(Pose(p.x, p.y, p.z, heading, pitch), xyz, False, False)
                self.pose = res.pose
                self._accumulate(res, dt)
            else:
                self.surge_speed = 0.0  # disarmed: the thrusters stop, the vehicle comes to rest
            self._rates_and_battery(p, dt)
            self.trajectory.append(
                {
                    "t": self.sim_time,
                    "x": self.pose.x,
                    "y": self.pose.y,
                    "z": self.pose.z,
                    "heading": self.pose.heading,
                    "pitch": self.pose.pitch,
                    "armed": self.armed,
                    "yaw_rate_dps": yaw_rate,
                    "lean_deg": lean_deg,
                    "surge_c": surge_c,
                    "climb_mps": climb,
                }
            )

    def _rates_and_battery(self, before: Pose, dt: float) -> None:
        """Velocity (NED), pitch / yaw rates over the last physics step; battery drain."""
        p = self.pose
        if dt > 0:
            self.velocity = ((p.y - before.y) / dt, (p.x - before.x) / dt, -(p.z - before.z) / dt)
            d_yaw = ned_yaw(p.heading) - ned_yaw(before.heading)
            d_yaw = math.atan2(math.sin(d_yaw), math.cos(d_yaw))
            self.body_rates = ((p.pitch - before.pitch) / dt, d_yaw / dt)
        b = self.config.battery
        amps = b.idle_a
        if self.armed:
            amps += sum(b.thruster_max_a * abs(o) ** 1.5 for o in vectored_outputs(self.channels))
        self.battery_current_a = amps
        self.battery_used_mah += amps * dt / 3.6  # A·s → mAh

    def _accumulate(self, res: StepResult, dt: float) -> None:
        """Gather sub-steps into one StepResult per control period for the metrics."""
        path = res.path if not self._period_path else res.path[1:]
        self._period_path.append(path)
        self._period_events[0] |= res.collided
        self._period_events[1] |= res.out_of_site
        self._period_t += dt
        if self._period_t + 1e-9 >= self.config.vehicle.period_s:
            self._flush_period()

    def _flush_period(self) -> None:
        """Feed the gathered period (or the partial one, at disarm / stop) to the metrics."""
        if self._period_path:
            full = np.concatenate(self._period_path, axis=0)
            self.metrics.add(StepResult(self.pose, full, *self._period_events))
        self._period_path, self._period_t = [], 0.0
        self._period_events = [False, False]

    # --- camera ---------------------------------------------------------------------------
    def _render_once(self) -> None:
        with self._lock:
            pose, t = self.pose, self.sim_time
        frame = self.renderer.render(pose, self._rng)
        with self._lock:
            seq = 0 if self._frame is None else self._frame[0] + 1
            self._frame = (seq, t, frame.rgb)

    def _render_loop(self) -> None:
        period = 1.0 / self.config.camera_fps
        while not self._stop.is_set():
            t0 = time.monotonic()
            self._render_once()
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    def sonar_reading(self) -> float | None:
        """The forward sonar's newest reading (a new ping every ``1/rate_hz`` s of sim time)."""
        with self._lock:
            t, value = self._sonar_last
            if self.sim_time - t >= 1.0 / self._sonar.config.rate_hz:
                value = self._sonar.measure(self.pose)
                self._sonar_last = (self.sim_time, value)
            return value

    def frame_png(self, after: int) -> tuple[int, float, bytes] | None:
        """The newest frame as PNG if its sequence number is above ``after``."""
        from uivnav.deploy.recording import png_bytes

        with self._lock:
            if self._frame is None or self._frame[0] <= after:
                return None
            seq, t, rgb = self._frame
            cached = self._png if self._png and self._png[0] == seq else None
        if cached is None:
            cached = (seq, png_bytes(rgb))
            with self._lock:
                self._png = cached
        return seq, t, cached[1]


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def _handler(sim: SimVehicle):
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # keep-alive: the source polls at 20 Hz

        def log_message(self, *args) -> None:  # quiet: one request per poll
            return

        def _json(self, doc: dict) -> None:
            body = json.dumps(doc).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            url = urlparse(self.path)
            if url.path == "/info":
                cam = sim.config.camera
                self._json(
                    {
                        "width": cam.width,
                        "height": cam.height,
                        "site": sim.site.name,
                        "time_scale": sim.config.time_scale,
                        "period_s": sim.config.vehicle.period_s,
                    }
                )
            elif url.path == "/state":
                self._json(sim.state())
            elif url.path == "/frame":
                try:
                    after = int(parse_qs(url.query).get("after", ["-1"])[0])
                except ValueError:
                    self.send_error(400, "after must be an integer")
                    return
                got = sim.frame_png(after)
                if got is None:
                    self.send_response(204)
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                seq, t, png = got
                self.send_response(200)
                self.send_header("Content-Type", "image/png")
                self.send_header("Content-Length", str(len(png)))
                self.send_header("X-Frame-Seq", str(seq))
                self.send_header("X-Sim-Time", f"{t:.3f}")
                self.end_headers()
                self.wfile.write(png)
            else:
                self.send_error(404, "endpoints: /info, /frame?after=SEQ, /state")

    return Handler


# --- the `uivnav sim-vehicle` entry point ----------------------------------------------------


@dataclass(frozen=True)
class SimServeConfig:
    """``uivnav sim-vehicle``: a scenario name or site YAML, how long, where the log goes."""

    site: str = "grid_world"  # scenario name or site-map YAML file
    sim: SimVehicleConfig = field(default_factory=SimVehicleConfig)
    duration_s: float | None = None  # stop after this many wall seconds (default: at Ctrl-C)
    trajectory: str | None = None  # write the trajectory and metrics here (.json)

    def __post_init__(self) -> None:
        if self.duration_s is not None and not self.duration_s > 0:
            raise UivnavError(f"duration must be positive, got {self.duration_s!r}")
        if self.trajectory is not None and not self.trajectory.endswith(".json"):
            raise UivnavError(f"trajectory file {self.trajectory!r} must end in .json")


def load_site_spec(spec: str) -> SiteMap:
    """A site YAML path (``*.yaml``/``*.yml``) or a benchmark scenario name."""
    if spec.endswith((".yaml", ".yml")):
        from uivnav.sim.world import load_site

        return load_site(spec)
    from uivnav.sim.scenarios import scenario

    return scenario(spec)


def serve(cfg: SimServeConfig, stream=None) -> dict:
    """Run the emulator until ``duration_s`` (wall) or Ctrl-C; save the trajectory; metrics."""
    import sys

    stream = stream or sys.stderr
    sim = SimVehicle(load_site_spec(cfg.site), cfg.sim)
    with sim:
        stream.write(
            f"sim-vehicle on site {sim.site.name!r}: MAVLink {cfg.sim.connection}, "
            f"camera {sim.frame_url}/frame (deploy --source sim:127.0.0.1:{sim.frame_port}); "
            + (f"sonar {cfg.sim.sonar} (Ping protocol); " if cfg.sim.sonar else "")
            + "Ctrl-C stops\n"
        )
        stream.flush()
        end = math.inf if cfg.duration_s is None else time.monotonic() + cfg.duration_s
        try:
            while time.monotonic() < end and sim.failure is None:
                time.sleep(min(0.1, max(0.0, end - time.monotonic())))
        except KeyboardInterrupt:
            stream.write("sim-vehicle: interrupted\n")
    if cfg.trajectory:
        sim.save(cfg.trajectory)
    if sim.failure is not None:
        raise UivnavError(f"sim-vehicle stopped: {sim.failure}")
    return sim.summary()
