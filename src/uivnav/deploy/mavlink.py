"""ArduSub over MAVLink (pymavlink): heartbeat, mode, arm/disarm and RC_CHANNELS_OVERRIDE.

ArduSub RC input channels (1-based), as documented by ArduSub ("RC input and output",
https://www.ardusub.com/developers/rc-input-and-output.html) and ArduPilot's Sub docs
("Default Sub Hardware Configuration → MAVLink Overrides", ardupilot.org/sub/docs/
sub-hardware.html, which lists the same map 0-based): 1 pitch, 2 roll, 3 throttle (heave),
4 yaw, 5 forward (surge), 6 lateral, 7 camera pan, 8 camera tilt, 9 lights 1, 10 lights 2,
11 video switch. The RCMAP_* parameters can move them; :data:`ARDUSUB_CHANNELS` is the default.

RC_CHANNELS_OVERRIDE semantics for channels 1–8 (MAVLink common.xml): UINT16_MAX (65535)
means "ignore this field" and 0 means "release this channel back to the RC radio". We command
pitch, yaw, surge and heave with the PWM law, hold roll and lateral at 1500 µs, leave camera
channels 7–8 alone (65535), and on :meth:`MavlinkVehicle.release` send 0 on the channels we
command, so nothing of ours keeps overriding the pilot.

The held override is re-sent at ``override_hz`` (ArduSub treats pilot input as lost after its
FS_PILOT_TIMEOUT without any), and our own GCS heartbeat goes out at ``gcs_heartbeat_hz``; both
from one I/O thread that also reads the vehicle's HEARTBEAT, ATTITUDE and LOCAL_POSITION_NED.
BlueOS forwards MAVLink to the topside on UDP 14550 by default, hence the default connection
``udpin:0.0.0.0:14550`` (add a BlueOS endpoint on another port to run alongside QGC).

Connections are checked before anything opens (:func:`parse_link`, :func:`open_link`): network
links need ``HOST:PORT`` with a port in 1..65535, and the host of an outgoing link (``udpout:``,
``tcp:``) is resolved up front; serial links are a device path (``/dev/ttyACM0``,
``/dev/serial/by-id/…``, ``COM3`` on Windows) with an optional ``,BAUD`` (default 115200), opened
with pyserial, and a missing device is a one-line error.

The link talks to the vehicle only (:mod:`uivnav.deploy.link_guard`): a UDP link is pinned to
the first peer whose HEARTBEAT is an ArduPilot submarine with system id ``vehicle_system``, never
sends to another address, drops (and counts, and warns once about) every foreign datagram, and
does not follow the vehicle to a new address — the pinned peer falls silent and the lost-link
failsafe acts. With ``signing_key`` (a file holding the passphrase given to MAVProxy's
``signing setup`` or QGC) the link is MAVLink 2 signed both ways and refuses unsigned or
wrongly signed packets.

Another ground station (QGC, a second script) overriding RC at the same time as we do is
noticed: ArduSub reports the RC input it acts on in RC_CHANNELS, and when our axes there differ
from every override we sent in the last ``rc_settle_s`` by more than ``rc_tolerance_us`` for
longer than ``rc_grace_s``, :attr:`VehicleStatus.foreign_rc` says so and the deploy loop fails
safe.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass

from uivnav.actions import Action
from uivnav.deploy.ardusub import ArduSubParams, FirmwareLaw
from uivnav.deploy.pwm import PWM_NEUTRAL, PwmCommand, PwmConfig
from uivnav.deploy.vehicle import VehicleInterface, VehicleStatus
from uivnav.errors import UivnavError

log = logging.getLogger(__name__)

ARDUSUB_CHANNELS = {"pitch": 1, "roll": 2, "heave": 3, "yaw": 4, "surge": 5, "lateral": 6}
"""Default ArduSub RC input channel (1-based) of each motion axis (see the module docstring)."""
CHANNEL_IGNORE = 65535
CHANNEL_RELEASE = 0
N_OVERRIDE_CHANNELS = 8
_CMD_ARM = 400  # MAV_CMD_COMPONENT_ARM_DISARM
_CMD_SET_MODE = 176  # MAV_CMD_DO_SET_MODE
_CMD_SET_MESSAGE_INTERVAL = 511
_ACK_OK = (0, 5)  # MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS
STREAMS_HZ = {
    # what the loop reads: attitude for the memory and the safety layer, RC_CHANNELS for the
    # foreign-RC check, the rest for the recording and the operator
    "ATTITUDE": 10.0,
    "RC_CHANNELS": 10.0,
    "SERVO_OUTPUT_RAW": 2.0,
    "SYS_STATUS": 2.0,
    "VFR_HUD": 4.0,
    "DISTANCE_SENSOR": 5.0,
    "LOCAL_POSITION_NED": 2.0,
    "GLOBAL_POSITION_INT": 2.0,
}
"""Telemetry requested at connect (SET_MESSAGE_INTERVAL), Hz."""
OPTIONAL_STREAMS = {
    "DISTANCE_SENSOR": "no downward rangefinder reported",
    "LOCAL_POSITION_NED": "",
    "GLOBAL_POSITION_INT": "",
}
"""Streams a vehicle may rightly lack (no rangefinder; no GPS or DVL): never warned about, or
said as a note."""
DATA_STREAM_GROUPS_HZ = {2: 2, 3: 10, 6: 2, 10: 10, 11: 4, 12: 5}
"""REQUEST_DATA_STREAM fallback (MAV_DATA_STREAM id → Hz): EXTENDED_STATUS, RC_CHANNELS,
POSITION, EXTRA1 (ATTITUDE), EXTRA2 (VFR_HUD), EXTRA3 (DISTANCE_SENSOR)."""
LAWS = ("firmware", "pwm")
MODE_ALIASES = {"DEPTH_HOLD": "ALT_HOLD"}
"""Mode names people use for ArduSub's: its depth hold is called ALT_HOLD."""
EXTRA_MODES = {"SURFTRAK": 21}
"""ArduSub modes pymavlink's table lacks, by number (SURFTRAK: altitude over the seabed)."""
NETWORK_KINDS = ("udpin", "udpout", "udp", "tcp", "tcpin")
"""pymavlink's network link kinds; ``udp:`` is its legacy name of ``udpin:`` (it binds)."""
OUTGOING_KINDS = ("udpout", "tcp")
CONNECTION_PREFIXES = tuple(f"{k}:" for k in NETWORK_KINDS) + ("/dev/", "COM")
DEFAULT_BAUD = 115200


class _Refused(UivnavError):
    """The vehicle answered a command with a refusing COMMAND_ACK."""


@dataclass(frozen=True)
class Link:
    """One parsed MAVLink connection: ``kind`` is a network kind or ``serial``."""

    spec: str
    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    @property
    def pymavlink_device(self) -> str:
        """The device string pymavlink's ``mavlink_connection`` takes."""
        return self.device if self.kind == "serial" else self.spec


def parse_link(spec, kinds: tuple[str, ...] = NETWORK_KINDS + ("serial",)) -> Link:
    """Check a connection string's form (no I/O): ``KIND:HOST:PORT`` or ``DEVICE[,BAUD]``."""
    allowed = ", ".join(f"{k}:" if k != "serial" else "/dev/… (serial)" for k in kinds)
    if not isinstance(spec, str) or not spec.startswith(CONNECTION_PREFIXES):
        raise UivnavError(
            f"MAVLink connection {spec!r} must start with one of {allowed} "
            "(e.g. udpin:0.0.0.0:14550)"
        )
    if spec.startswith(("/dev/", "COM")):
        if "serial" not in kinds:
            raise UivnavError(f"MAVLink connection {spec!r}: serial links are not supported here")
        device, _, baud_text = spec.partition(",")
        try:
            baud = int(baud_text) if baud_text else DEFAULT_BAUD
        except ValueError:
            baud = 0
        if not 50 <= baud <= 20_000_000 or device in ("/dev/", "COM") or device.endswith("/"):
            raise UivnavError(
                f"MAVLink serial connection {spec!r} must be DEVICE[,BAUD] with a baud rate in "
                "50..20000000 (e.g. /dev/ttyACM0,115200)"
            )
        return Link(spec, "serial", device=device, baud=baud)
    kind, _, rest = spec.partition(":")
    if kind not in kinds:
        raise UivnavError(f"MAVLink connection {spec!r} must start with one of {allowed}")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not port_text.isdigit():
        raise UivnavError(f"MAVLink connection {spec!r} must be {kind}:HOST:PORT")
    port = int(port_text)
    if not 1 <= port <= 65535:
        raise UivnavError(f"MAVLink connection {spec!r}: port {port} is out of range 1..65535")
    if kind in OUTGOING_KINDS and not host:
        raise UivnavError(f"MAVLink connection {spec!r} needs a host to send to")
    return Link(spec, kind, host=host, port=port)


def open_link(link: Link, system_id: int | None = None, **kwargs):
    """Open a checked link with pymavlink (MAVLink 2, ardupilotmega dialect): host resolved
    and device present first, every failure a one-line :class:`UivnavError`. ``kwargs`` go
    to ``mavlink_connection``. With ``system_id`` a UDP link is a
    :class:`~uivnav.deploy.link_guard.GuardedUdp` pinned to that vehicle."""
    from pymavlink import mavutil

    if link.kind == "serial":
        try:
            import serial  # noqa: F401 - pymavlink opens serial ports with pyserial
        except ImportError:
            raise UivnavError("serial MAVLink links need pyserial (pip install pyserial)") from None
        if link.device.startswith("/dev/") and not os.path.exists(link.device):
            raise UivnavError(
                f"serial device {link.device} does not exist (is the autopilot plugged in? "
                "ls /dev/serial/by-id/ lists the connected ones)"
            )
        kwargs = {**kwargs, "baud": link.baud}
    elif link.host:
        sock_type = socket.SOCK_STREAM if link.kind.startswith("tcp") else socket.SOCK_DGRAM
        try:
            socket.getaddrinfo(link.host, link.port, socket.AF_INET, sock_type)
        except (socket.gaierror, UnicodeError) as exc:
            raise UivnavError(
                f"MAVLink connection {link.spec!r}: cannot resolve host {link.host!r} ({exc})"
            ) from None
    # ArduSub speaks MAVLink 2 with the ardupilotmega dialect; pymavlink picks the wire
    # version from this variable (and sets it itself when it first hears a MAVLink 2 packet)
    os.environ.setdefault("MAVLINK20", "1")
    try:
        if system_id is not None and link.kind in ("udpin", "udp", "udpout"):
            from uivnav.deploy.link_guard import GuardedUdp

            mavutil.set_dialect("ardupilotmega")
            return GuardedUdp(
                f"{link.host}:{link.port}",
                input=link.kind != "udpout",
                system_id=system_id,
                source_system=kwargs.get("source_system", 255),
                source_component=kwargs.get("source_component", 0),
            )
        return mavutil.mavlink_connection(link.pymavlink_device, dialect="ardupilotmega", **kwargs)
    except (OSError, ValueError, OverflowError) as exc:
        raise UivnavError(f"cannot open MAVLink connection {link.spec!r}: {exc}") from None


def override_channels(pwm: PwmCommand) -> list[int]:
    """RC_CHANNELS_OVERRIDE values chan1..chan8 for one PWM command (ArduSub map)."""
    values = [CHANNEL_IGNORE] * N_OVERRIDE_CHANNELS
    for axis, ch in ARDUSUB_CHANNELS.items():
        values[ch - 1] = pwm.as_dict().get(axis, PWM_NEUTRAL)
    return values


def release_channels() -> list[int]:
    """chan1..chan8 that give our axes back to the pilot and leave the others untouched."""
    values = [CHANNEL_IGNORE] * N_OVERRIDE_CHANNELS
    for ch in ARDUSUB_CHANNELS.values():
        values[ch - 1] = CHANNEL_RELEASE
    return values


@dataclass(frozen=True)
class MavlinkConfig:
    """Where the autopilot is and how we talk to it. Defaults fit a BlueROV2 behind BlueOS.

    ``rc_tolerance_us`` / ``rc_settle_s`` / ``rc_grace_s``: how far RC_CHANNELS may read from
    our override, how long an override we sent still counts as ours, and how long a foreign
    value must persist before :attr:`VehicleStatus.foreign_rc` reports another ground station.
    ``attitude_max_age_s``: an ATTITUDE older than this is reported as none (a stalled stream
    must not freeze the memory's heading; ArduSub streams it at ~10 Hz).
    ``vehicle_system``: the vehicle's MAVLink system id (ArduSub's SYSID_THISMAV, 1 by default);
    only its HEARTBEAT pins the link. ``signing_key``: a file with the MAVLink 2 signing
    passphrase (the module docstring), or none for an unsigned link. ``stream_check_s``: how
    long after asking for telemetry a stream that has not come is warned about by name.
    ``ready_timeout_s``: how long a refused mode change or arming is retried (after boot
    ArduSub refuses both for some seconds, until its estimates and pre-arm checks are good).
    ``law``: ``firmware`` realizes each action in ArduSub's terms
    (:class:`~uivnav.deploy.ardusub.FirmwareLaw`: a heading controller on ATTITUDE, pitch by
    frame, with the parameters read at connect within ``param_timeout_s``); ``pwm`` holds the
    paper's PWM law for the period (a vehicle whose channels are per-period changes).
    """

    connection: str = "udpin:0.0.0.0:14550"
    connect_timeout_s: float = 10.0
    command_timeout_s: float = 3.0
    gcs_heartbeat_hz: float = 1.0
    override_hz: float = 10.0
    source_system: int = 255
    source_component: int = 190  # MAV_COMP_ID_MISSIONPLANNER, as ground stations use
    rc_tolerance_us: int = 10
    rc_settle_s: float = 0.6
    rc_grace_s: float = 0.3
    attitude_max_age_s: float = 1.0
    vehicle_system: int = 1
    signing_key: str | None = None
    stream_check_s: float = 3.0
    ready_timeout_s: float = 30.0
    law: str = "firmware"
    param_timeout_s: float = 2.0

    def __post_init__(self) -> None:
        parse_link(self.connection)
        if isinstance(self.vehicle_system, bool) or not 1 <= self.vehicle_system <= 255:
            raise UivnavError(f"vehicle_system must be 1..255, got {self.vehicle_system!r}")
        if self.law not in LAWS:
            raise UivnavError(f"MAVLink law must be one of {LAWS}, got {self.law!r}")
        if self.signing_key is not None and not str(self.signing_key).strip():
            raise UivnavError("signing_key must name a file holding the passphrase")
        for name in (
            "attitude_max_age_s",
            "ready_timeout_s",
            "param_timeout_s",
            "stream_check_s",
            "connect_timeout_s",
            "command_timeout_s",
            "gcs_heartbeat_hz",
            "override_hz",
            "rc_settle_s",
            "rc_grace_s",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 < value <= 600):
                raise UivnavError(f"MAVLink {name} must be in (0, 600], got {value!r}")
        if not 1 <= self.source_system <= 255:
            raise UivnavError(f"MAVLink source_system must be 1..255, got {self.source_system}")
        if not 0 <= self.rc_tolerance_us <= 400:
            raise UivnavError(f"rc_tolerance_us must be 0..400, got {self.rc_tolerance_us!r}")

    @property
    def link(self) -> Link:
        return parse_link(self.connection)


class MavlinkVehicle(VehicleInterface):
    """An ArduSub vehicle over pymavlink; thread-safe (one lock guards the connection)."""

    name = "mavlink"

    def __init__(self, config: MavlinkConfig | None = None) -> None:
        self.config = config or MavlinkConfig()
        self._conn = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._override: list[int] | None = None
        self._sent: deque[tuple[float, list[int]]] = deque()
        self._foreign: tuple[float, float, str] | None = None  # first seen, last seen, what
        self._last_hb: float | None = None
        self._armed = False
        self._mode = ""
        self._custom_mode: int | None = None
        self._attitude: tuple[float, float, float] | None = None
        self._attitude_at = -math.inf  # monotonic time of the last ATTITUDE
        self._position: tuple[float, float, float] | None = None
        self._message = ""
        self._message_at = -math.inf  # monotonic time of the last STATUSTEXT
        self._seen: set[str] = set()  # message types the vehicle has sent
        self._streams_asked_at: float | None = None
        self._params: dict[str, float] = {}  # PARAM_VALUE by name
        self.firmware = ArduSubParams()  # the law's parameters, read at connect
        self._params_missing: tuple[str, ...] = ()
        self._law: FirmwareLaw | None = None
        self._law_on = False  # the law, not a fixed PWM, drives the override
        self._acks: dict[int, int] = {}
        self._other_heartbeat = ""  # a HEARTBEAT that was not our vehicle's, for the error
        self.overrides_sent = 0  # RC_CHANNELS_OVERRIDE packets handed to the link

    # --- link -----------------------------------------------------------------------------
    def connect(self) -> None:
        from uivnav.deploy.link_guard import load_signing_key, sign

        cfg = self.config
        key = None if cfg.signing_key is None else load_signing_key(cfg.signing_key)
        conn = open_link(
            cfg.link,
            system_id=cfg.vehicle_system,
            source_system=cfg.source_system,
            source_component=cfg.source_component,
            autoreconnect=False,
            retries=0,  # one TCP attempt: a refused connection fails at once
        )
        if key is not None:
            sign(conn, key)
        self._conn = conn
        deadline = time.monotonic() + cfg.connect_timeout_s
        hb = None
        try:
            while time.monotonic() < deadline and hb is None:
                self._send_gcs_heartbeat()  # a udpout/tcp autopilot learns our address from it
                hb = self._wait_vehicle_heartbeat(min(0.5, max(0.0, deadline - time.monotonic())))
        except OSError as exc:
            self.disconnect()
            raise UivnavError(f"MAVLink connection {cfg.connection!r} failed: {exc}") from None
        if hb is None:
            refused = self._refused_signatures()
            self.disconnect()
            why = "is the autopilot running and sending to this address?"
            if self._other_heartbeat:
                why = f"heard only {self._other_heartbeat}"
            elif refused:
                why = f"{refused} packets refused: unsigned or signed with another key"
            raise UivnavError(
                f"no vehicle heartbeat (ArduSub, system {cfg.vehicle_system}) on "
                f"{cfg.connection!r} within {cfg.connect_timeout_s:g} s ({why})"
            )
        conn.target_system = hb.get_srcSystem()
        conn.target_component = hb.get_srcComponent()
        self._on_message(hb)
        log.info(
            "MAVLink: vehicle %d/%d on %s, mode %s",
            conn.target_system,
            conn.target_component,
            cfg.connection,
            self._mode,
        )
        self._stop.clear()
        self._thread = threading.Thread(target=self._io_loop, name="mavlink-io", daemon=True)
        self._thread.start()
        try:
            if cfg.law == "firmware":
                self._read_parameters()
            self._request_streams()
        except OSError as exc:
            self.disconnect()
            raise UivnavError(f"MAVLink connection {cfg.connection!r} failed: {exc}") from None

    def disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    # --- commands -------------------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        conn = self._require()
        mapping = {**EXTRA_MODES, **(conn.mode_mapping() or {})}
        mode = MODE_ALIASES.get(mode, mode)
        if mode not in mapping:
            raise UivnavError(
                f"unknown flight mode {mode!r} for this vehicle; "
                f"known: {', '.join(sorted(mapping))}"
            )
        number = mapping[mode]
        self._until_ready(
            lambda: conn.set_mode(number),
            _CMD_SET_MODE,
            f"mode {mode}",
            lambda: self._custom_mode == number,
        )

    def arm(self) -> None:
        conn = self._require()
        self._until_ready(conn.arducopter_arm, _CMD_ARM, "arming", lambda: self._armed)

    def _until_ready(self, send, command_id: int, what: str, confirmed) -> None:
        """:meth:`_command`, retried every second while the vehicle refuses it, up to
        ``ready_timeout_s``: after boot ArduSub refuses ALT_HOLD until its depth estimate is
        up ("need alt estimate") and arming until its pre-arm checks pass."""
        deadline = time.monotonic() + self.config.ready_timeout_s
        tries = 0
        while True:
            tries += 1
            try:
                self._command(send, command_id, what, confirmed)
                return
            except _Refused as exc:
                if time.monotonic() + 1.0 > deadline:
                    raise UivnavError(
                        f"{exc} ({tries} tries in {self.config.ready_timeout_s:g} s)"
                    ) from None
                log.warning("%s; retrying in 1 s", exc)
                time.sleep(1.0)

    def disarm(self) -> None:
        conn = self._require()
        self._command(conn.arducopter_disarm, _CMD_ARM, "disarming", lambda: not self._armed)

    def send_pwm(self, pwm: PwmCommand) -> None:
        with self._lock:
            self._law_on = False
            if self._law is not None:
                self._law.reset()  # a fixed PWM (neutral on a failsafe) levels the vehicle
            self._hold(pwm)

    def send_action(self, action: Action, config: PwmConfig, period_s: float) -> PwmCommand:
        if self.config.law == "pwm":
            return super().send_action(action, config, period_s)
        with self._lock:
            if self._law is None or self._law.pwm_config != config:
                self._law = FirmwareLaw(self.firmware, config)
            pwm = self._law.command(action, self._yaw_now(), period_s)
            self._law_on = True
            self._hold(pwm)
        return pwm

    def release(self) -> None:
        with self._lock:
            self._law_on = False
            self._override = None
            self._sent.clear()
            self._foreign = None
            self._send_override(release_channels())  # nothing when not connected

    def status(self) -> VehicleStatus:
        with self._lock:
            now = time.monotonic()
            age = math.inf if self._last_hb is None else now - self._last_hb
            fresh = now - self._attitude_at <= self.config.attitude_max_age_s
            return VehicleStatus(
                connected=self._conn is not None,
                heartbeat_age_s=age,
                armed=self._armed,
                mode=self._mode,
                attitude=self._attitude if fresh else None,
                position=self._position,
                message=self._message,
                foreign_rc=self._foreign_rc(now),
                link_warnings=self._link_warnings(),
                foreign_packets=self._foreign_packets(),
            )

    # --- internals ------------------------------------------------------------------------
    def _require(self):
        if self._conn is None:
            raise UivnavError("the MAVLink vehicle is not connected")
        return self._conn

    def _command(self, send, command_id: int, what: str, confirmed) -> None:
        """Send a command, then wait until a heartbeat confirms it or an ACK refuses it
        (:class:`_Refused`). Errors quote the vehicle's STATUSTEXT only if sent since."""
        with self._lock:
            self._acks.pop(command_id, None)
            sent_at = time.monotonic()
            send()
        deadline = sent_at + self.config.command_timeout_s
        while time.monotonic() < deadline:
            if confirmed():
                return
            result = self._acks.get(command_id)
            if result is not None and result not in _ACK_OK:
                time.sleep(0.1)  # ArduSub sends the reason (STATUSTEXT) beside the ACK
                said = self._message if self._message_at >= sent_at else ""
                raise _Refused(
                    f"vehicle refused {what} (MAV_RESULT {result})" + (f": {said}" if said else "")
                )
            time.sleep(0.02)
        said = self._message if self._message_at >= sent_at else ""
        raise UivnavError(
            f"vehicle did not confirm {what} within {self.config.command_timeout_s:g} s"
            + (f" (it said: {said})" if said else " (it said nothing since)")
        )

    def _request_streams(self) -> None:
        """Ask for the telemetry the loop reads: SET_MESSAGE_INTERVAL per message; where the
        vehicle does not accept that, REQUEST_DATA_STREAM per group (which ArduPilot saves in
        its SRn_* parameters, hence second)."""
        from pymavlink import mavutil

        conn = self._require()
        with self._lock:
            self._acks.pop(_CMD_SET_MESSAGE_INTERVAL, None)
            for name, hz in STREAMS_HZ.items():
                msg_id = getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{name}")
                conn.mav.command_long_send(
                    conn.target_system,
                    conn.target_component,
                    _CMD_SET_MESSAGE_INTERVAL,
                    0,
                    msg_id,
                    1e6 / min(50.0, hz * self.firmware.speedup),
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            self._streams_asked_at = time.monotonic()
        deadline = self._streams_asked_at + min(1.0, self.config.command_timeout_s)
        while time.monotonic() < deadline:
            if self._acks.get(_CMD_SET_MESSAGE_INTERVAL) in _ACK_OK:
                return
            time.sleep(0.02)
        log.info("MAVLink: SET_MESSAGE_INTERVAL not accepted; asking with REQUEST_DATA_STREAM")
        with self._lock:
            for stream_id, hz in DATA_STREAM_GROUPS_HZ.items():
                conn.mav.request_data_stream_send(
                    conn.target_system, conn.target_component, stream_id, hz, 1
                )

    def _missing_streams(self) -> list[str]:
        """Warnings for asked-for streams that have not come within ``stream_check_s``."""
        asked = self._streams_asked_at
        if asked is None or time.monotonic() - asked < self.config.stream_check_s:
            return []
        out = []
        for name in STREAMS_HZ:
            if name in self._seen:
                continue
            if name not in OPTIONAL_STREAMS:
                why = {
                    "ATTITUDE": ": the survey memory runs on the commanded heading",
                    "RC_CHANNELS": ": another ground station's override cannot be noticed",
                }.get(name, "")
                out.append(f"no {name} from the vehicle although asked for{why}")
            elif OPTIONAL_STREAMS[name]:
                out.append(f"no {name}: {OPTIONAL_STREAMS[name]}")
        return out

    def _wait_vehicle_heartbeat(self, timeout: float):
        deadline = time.monotonic() + timeout
        from pymavlink import mavutil

        from uivnav.deploy.link_guard import is_vehicle_heartbeat

        while True:
            msg = self._conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
            if is_vehicle_heartbeat(msg, self.config.vehicle_system):
                return msg
            if msg is not None and msg.type != mavutil.mavlink.MAV_TYPE_GCS:
                self._other_heartbeat = (
                    f"a HEARTBEAT of system {msg.get_srcSystem()} with MAV_TYPE {msg.type} and "
                    f"MAV_AUTOPILOT {msg.autopilot}, not an ArduPilot submarine (MAV_TYPE 12, "
                    f"MAV_AUTOPILOT 3) with system id {self.config.vehicle_system}"
                )
            if time.monotonic() >= deadline:
                return None

    def _hold(self, pwm: PwmCommand, send: bool = True) -> None:
        """Make ``pwm`` the override held (and re-sent at ``override_hz``); lock held."""
        channels = override_channels(pwm)
        if channels != self._override:
            now = time.monotonic()
            self._sent.append((now, channels))
            while len(self._sent) > 1 and now - self._sent[1][0] > self.config.rc_settle_s:
                self._sent.popleft()  # as _check_rc trims: without RC_CHANNELS it must too
        self._override = channels
        if send:
            self._send_override(channels)

    def _yaw_now(self) -> float | None:
        """The vehicle's NED yaw from a fresh ATTITUDE, or None."""
        if time.monotonic() - self._attitude_at > self.config.attitude_max_age_s:
            return None
        return self._attitude[2]

    def _read_parameters(self) -> None:
        """Read the law's parameters (PARAM_REQUEST_READ); ArduSub's defaults for any that do
        not come within ``param_timeout_s`` (said once)."""
        conn = self._require()
        names = ArduSubParams.names()
        with self._lock:
            for name in names:
                conn.mav.param_request_read_send(
                    conn.target_system, conn.target_component, name.encode("ascii"), -1
                )
        deadline = time.monotonic() + self.config.param_timeout_s
        while time.monotonic() < deadline and not all(n in self._params for n in names):
            time.sleep(0.02)
        with self._lock:
            got = {n: self._params[n] for n in names if n in self._params}
            got = {n: v for n, v in got.items() if ArduSubParams.sane(n, v)}
            self.firmware = ArduSubParams(**got)
            # a real vehicle has no SIM_SPEEDUP: its absence is no fault
            self._params_missing = tuple(n for n in names if n not in got and n != "SIM_SPEEDUP")
        log.info(
            "MAVLink: FRAME_CONFIG %d (%s), ACRO_YAW_P %g",
            self.firmware.FRAME_CONFIG,
            "can pitch" if self.firmware.can_pitch else "cannot pitch: pitch classes as heave",
            self.firmware.ACRO_YAW_P,
        )

    def _refused_signatures(self) -> int:
        """Packets the link refused for their signature (the pinned peer's and before)."""
        conn = self._conn
        if conn is None or conn.mav.signing.secret_key is None:
            return 0
        return int(conn.mav.signing.reject_count) + int(getattr(conn, "refused_before_pinning", 0))

    def _foreign_packets(self) -> int:
        conn = self._conn
        if conn is None:
            return 0
        return int(getattr(conn, "foreign_datagrams", 0)) + int(conn.mav.signing.reject_count)

    def _link_warnings(self) -> tuple[str, ...]:
        """Standing facts about the link, each worded without counts (said once each)."""
        conn = self._conn
        out = []
        peer = getattr(conn, "peer", None)
        pinned = "" if peer is None else f"{peer[0]}:{peer[1]}"
        foreign = getattr(conn, "foreign_peer", None)
        if foreign is not None:  # one warning, however many senders: the first is named
            out.append(
                f"ignoring MAVLink from other addresses (first {foreign[0]}:{foreign[1]}): the "
                f"link is pinned to the vehicle at {pinned}"
            )
        elsewhere = getattr(conn, "vehicle_elsewhere", None)
        if elsewhere is not None:
            addr = elsewhere[0]
            out.append(
                f"a HEARTBEAT of system {self.config.vehicle_system} came from {addr[0]}:{addr[1]},"
                f" not the pinned {pinned}: not followed (restart deploy if the vehicle moved)"
            )
        if self._refused_signatures():
            out.append("refusing unsigned or wrongly signed MAVLink packets (signing is on)")
        if self._params_missing:
            out.append(
                f"parameters not read ({', '.join(self._params_missing)}): ArduSub's defaults "
                "assumed for the firmware law"
            )
        return tuple(out + self._missing_streams())

    def _send_gcs_heartbeat(self) -> None:
        from pymavlink import mavutil

        m = mavutil.mavlink
        self._conn.mav.heartbeat_send(
            m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE
        )

    def _send_override(self, channels: list[int]) -> None:
        conn = self._conn
        if conn is None:
            return
        conn.mav.rc_channels_override_send(conn.target_system, conn.target_component, *channels)
        self.overrides_sent += 1

    def _io_loop(self) -> None:
        next_hb = next_override = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                if self._conn is None:
                    return
                try:
                    for _ in range(200):
                        msg = self._conn.recv_match(blocking=False)
                        if msg is None:
                            break
                        self._on_message(msg)
                    if now >= next_hb:
                        self._send_gcs_heartbeat()
                        next_hb = now + 1.0 / self.config.gcs_heartbeat_hz
                    if self._override is not None and now >= next_override:
                        if self._law_on:
                            self._hold(self._law.update(self._yaw_now()), send=False)
                        self._send_override(self._override)
                        hz = self.config.override_hz * self.firmware.speedup
                        next_override = now + 1.0 / min(50.0, hz)
                except Exception as exc:  # the thread lives on: the heartbeat age tells
                    if self._message != f"link error: {exc}":
                        log.warning("MAVLink I/O: %s: %s", type(exc).__name__, exc)
                    self._message = f"link error: {exc}"
            self._stop.wait(0.02)

    def _on_message(self, msg) -> None:
        from pymavlink import mavutil

        from uivnav.deploy.link_guard import is_vehicle_heartbeat

        kind = msg.get_type()
        target = getattr(self._conn, "target_system", 0)
        if target and msg.get_srcSystem() != target:
            return
        self._seen.add(kind)
        if kind == "HEARTBEAT":
            if not is_vehicle_heartbeat(msg, self.config.vehicle_system):
                return
            self._last_hb = time.monotonic()
            self._armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self._custom_mode = int(msg.custom_mode)
            self._mode = mavutil.mode_string_v10(msg)
        elif kind == "ATTITUDE":
            self._attitude = (float(msg.roll), float(msg.pitch), float(msg.yaw))
            self._attitude_at = time.monotonic()
        elif kind == "LOCAL_POSITION_NED":
            self._position = (float(msg.x), float(msg.y), float(msg.z))
        elif kind == "RC_CHANNELS":
            self._check_rc([int(getattr(msg, f"chan{i + 1}_raw")) for i in range(8)])
        elif kind == "PARAM_VALUE":
            self._params[str(msg.param_id)] = float(msg.param_value)
        elif kind == "STATUSTEXT":
            self._message = str(msg.text)
            self._message_at = time.monotonic()
            log.info("vehicle says: %s", self._message)
        elif kind == "COMMAND_ACK":
            self._acks[int(msg.command)] = int(msg.result)

    def _check_rc(self, seen: list[int]) -> None:
        """Compare the RC input the vehicle reports with what we sent (see the module doc)."""
        if self._override is None:
            return
        now = time.monotonic()
        cfg = self.config
        while len(self._sent) > 1 and now - self._sent[1][0] > cfg.rc_settle_s:
            self._sent.popleft()  # the oldest change stays: it is what we held since
        ours = [c for _, c in self._sent] or [self._override]
        diffs = None
        for sent in ours:
            diffs = [
                (axis, ch, seen[ch - 1], sent[ch - 1])
                for axis, ch in ARDUSUB_CHANNELS.items()
                if abs(seen[ch - 1] - sent[ch - 1]) > cfg.rc_tolerance_us
            ]
            if not diffs:
                return  # matches something we sent: ours
        axis, ch, got, want = diffs[0]
        what = f"RC channel {ch} ({axis}) reads {got} µs, we send {want} µs"
        first = self._foreign[0] if self._foreign else now
        self._foreign = (first, now, what)

    def _foreign_rc(self, now: float) -> str:
        if self._foreign is None:
            return ""
        first, last, what = self._foreign
        if now - last > max(2.0, 3 * self.config.rc_grace_s):
            self._foreign = None  # no foreign value for a while: gone
            return ""
        if last - first < self.config.rc_grace_s:
            return ""
        return f"another ground station is overriding RC: {what}"
