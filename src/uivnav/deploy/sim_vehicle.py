"""A simulated BlueROV2 that speaks ArduSub's MAVLink, for running the deploy loop end to end.

``uivnav sim-vehicle`` plays the autopilot side with pymavlink (so both ends use the real
protocol library) and moves the simulated vehicle of :mod:`uivnav.sim.vehicle`:

- HEARTBEAT at 1 Hz (MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA, the SAFETY_ARMED flag,
  ``custom_mode`` = ArduSub mode number, starting in MANUAL); MAV_CMD_COMPONENT_ARM_DISARM and
  MAV_CMD_DO_SET_MODE (and SET_MODE) are obeyed and acknowledged with COMMAND_ACK.
- RC_CHANNELS_OVERRIDE on ArduSub's channels (:data:`~uivnav.deploy.mavlink.ARDUSUB_CHANNELS`):
  65535 leaves a channel as is, 0 releases it (no RC here: it reads neutral), other values are
  clamped to 1100–1900 µs. Without any override for ``pilot_timeout_s`` every input goes
  neutral, as ArduSub's pilot-input failsafe does.
- While armed the inputs are decoded with the inverse of the PWM law
  (:func:`~uivnav.deploy.pwm.pwm_to_command`): a yaw / pitch command of ``c`` steps turns the
  vehicle at ``c·δ`` per control period (``vehicle.period_s``, the benchmark's turn per step),
  and the surge command flies at ``speed_mps · c / surge_command``, integrated continuously at
  ``physics_hz`` with the benchmark's collision sweep (:func:`uivnav.sim.vehicle.step`).
  Heave, roll and lateral are not simulated (the benchmark vehicle climbs by pitching) and the
  emulator never flies backwards.
- ATTITUDE, LOCAL_POSITION_NED (origin at the surface above the site's south-west corner) and
  GLOBAL_POSITION_INT (flat earth around ``origin_lat_deg``/``origin_lon_deg``) at 5 Hz.

Camera frames are rendered by :class:`uivnav.sim.render.Renderer` at ``camera_fps`` and served
over HTTP on 127.0.0.1 (read by :class:`uivnav.deploy.sources.SimFrameSource`):
``GET /info`` (JSON: camera size, site, time scale), ``GET /frame?after=SEQ`` (the newest
frame as PNG with headers ``X-Frame-Seq`` and ``X-Sim-Time``, or 204 when nothing newer than
SEQ exists), ``GET /state`` (JSON pose, armed, mode, metrics so far).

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
from dataclasses import asdict, dataclass, field, replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import numpy as np

from uivnav.actions import HOLD
from uivnav.deploy.mavlink import ARDUSUB_CHANNELS, CHANNEL_IGNORE, CHANNEL_RELEASE
from uivnav.deploy.pwm import PWM_HARD_MAX, PWM_HARD_MIN, PWM_NEUTRAL, PwmConfig, pwm_to_command
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.metrics import MetricsAccumulator
from uivnav.sim.vehicle import Pose, StepResult, VehicleConfig, start_pose, step
from uivnav.sim.world import SiteMap

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6_378_137.0
MODE_MANUAL = 19  # ArduSub custom_mode numbers (pymavlink's mode_mapping_sub)


@dataclass(frozen=True)
class SimVehicleConfig:
    """The emulator's link, clocks and the simulated vehicle / camera (defaults run)."""

    connection: str = "udpout:127.0.0.1:14550"
    frame_host: str = "127.0.0.1"
    frame_port: int = 8090
    time_scale: float = 1.0
    physics_hz: float = 50.0
    camera_fps: float = 5.0
    telemetry_hz: float = 5.0
    pilot_timeout_s: float = 3.0
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    pwm: PwmConfig = field(default_factory=PwmConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    water: str = "coastal_1C"
    seed: int = 0
    origin_lat_deg: float = 0.0
    origin_lon_deg: float = 0.0

    def __post_init__(self) -> None:
        if not self.connection.startswith(("udpout:", "udpin:", "tcpin:")):
            raise UivnavError(
                f"sim-vehicle connection {self.connection!r} must be udpout:, udpin: or tcpin:"
            )
        if not 0 <= int(self.frame_port) < 65536:
            raise UivnavError(f"frame_port must be 0..65535 (0: any free), got {self.frame_port}")
        for name, hi in (("time_scale", 100), ("physics_hz", 1000), ("camera_fps", 100)):
            v = getattr(self, name)
            if not 0 < v <= hi:
                raise UivnavError(f"sim-vehicle {name} must be in (0, {hi}], got {v!r}")
        if not 0 < self.telemetry_hz <= 100 or not 0 < self.pilot_timeout_s <= 60:
            raise UivnavError(
                f"telemetry_hz must be in (0, 100] and pilot_timeout_s in (0, 60], got "
                f"{self.telemetry_hz!r}, {self.pilot_timeout_s!r}"
            )
        if self.pwm.surge_command == 0:
            raise UivnavError("the sim-vehicle needs a non-zero PWM surge_command to scale speed")


def ned_yaw(heading: float) -> float:
    """Our CCW-from-east heading ψ → MAVLink yaw (clockwise from north), in (−π, π]."""
    yaw = math.pi / 2 - heading
    return math.atan2(math.sin(yaw), math.cos(yaw))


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
        self.link_cut = False
        self.sim_time = 0.0
        self.trajectory: list[dict] = []
        self.metrics = MetricsAccumulator(site, cfg.camera)
        self.metrics.look(self.pose)
        self._period_path: list[np.ndarray] = []
        self._period_t = 0.0
        self._period_events = [False, False]
        self._frame: tuple[int, float, np.ndarray] | None = None
        self._png: tuple[int, bytes] | None = None
        self.gcs_seen = False

    # --- lifecycle ------------------------------------------------------------------------
    def start(self) -> SimVehicle:
        from pymavlink import mavutil

        cfg = self.config
        self._render_once()  # also compiles the renderer before anyone asks for frames
        try:
            self._conn = mavutil.mavlink_connection(
                cfg.connection, source_system=1, source_component=1
            )
        except (OSError, ValueError) as exc:
            raise UivnavError(f"sim-vehicle cannot open {cfg.connection!r}: {exc}") from None
        try:
            self._http = ThreadingHTTPServer((cfg.frame_host, cfg.frame_port), _handler(self))
        except OSError as exc:
            self._conn.close()
            raise UivnavError(
                f"sim-vehicle cannot serve frames on {cfg.frame_host}:{cfg.frame_port}: {exc}"
            ) from None
        self._http.daemon_threads = True
        self._stop.clear()
        for target, name in (
            (self._mavlink_loop, "sim-mavlink"),
            (self._render_loop, "sim-render"),
            (self._http.serve_forever, "sim-http"),
        ):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        log.info("sim-vehicle: MAVLink on %s, frames on %s", cfg.connection, self.frame_url)
        return self

    def stop(self) -> None:
        self._stop.set()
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
            return {
                "t": self.sim_time,
                "pose": {"x": p.x, "y": p.y, "z": p.z, "heading": p.heading, "pitch": p.pitch},
                "armed": self.armed,
                "custom_mode": self.custom_mode,
                "channels": list(self.channels),
                "metrics": self.metrics.summary(),
            }

    # --- MAVLink + physics ----------------------------------------------------------------
    def _mavlink_loop(self) -> None:
        cfg = self.config
        dt_wall = 1.0 / cfg.physics_hz
        next_hb = next_tel = last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            elapsed, last = min(now - last, 0.5), now  # sim time follows the wall clock
            try:
                self._receive()
                if not self.link_cut and now >= next_hb:
                    self._send_heartbeat()
                    next_hb = now + 1.0
                if not self.link_cut and now >= next_tel:
                    self._send_telemetry()
                    next_tel = now + 1.0 / cfg.telemetry_hz
            except OSError as exc:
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
        if kind == "HEARTBEAT":
            self.gcs_seen = True
        elif kind == "COMMAND_LONG" and msg.target_system in (0, 1):
            result = m.MAV_RESULT_UNSUPPORTED
            if msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
                self._set_armed(msg.param1 >= 0.5)
                result = m.MAV_RESULT_ACCEPTED
            elif msg.command == m.MAV_CMD_DO_SET_MODE:
                result = self._set_mode(int(msg.param2))
            self._conn.mav.command_ack_send(msg.command, result)
        elif kind == "SET_MODE" and msg.target_system in (0, 1):
            self._set_mode(int(msg.custom_mode))
        elif kind == "RC_CHANNELS_OVERRIDE" and msg.target_system in (0, 1):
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

    def _set_armed(self, armed: bool) -> None:
        from pymavlink import mavutil

        with self._lock:
            changed = armed != self.armed
            self.armed = armed
            if changed and not armed:
                self._flush_period()
        if changed:
            text = b"Arming motors" if armed else b"Disarming motors"
            self._conn.mav.statustext_send(mavutil.mavlink.MAV_SEVERITY_INFO, text)
            self._send_heartbeat()

    def _set_mode(self, number: int) -> int:
        from pymavlink import mavutil

        if number not in mavutil.mode_mapping_sub:
            return mavutil.mavlink.MAV_RESULT_DENIED
        with self._lock:
            self.custom_mode = number
        self._send_heartbeat()
        return mavutil.mavlink.MAV_RESULT_ACCEPTED

    def _send_heartbeat(self) -> None:
        from pymavlink import mavutil

        m = mavutil.mavlink
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            base |= m.MAV_MODE_FLAG_SAFETY_ARMED
        status = m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY
        self._conn.mav.heartbeat_send(
            m.MAV_TYPE_SUBMARINE, m.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.custom_mode, status
        )

    def _send_telemetry(self) -> None:
        with self._lock:
            p, t = self.pose, self.sim_time
        ms = int(t * 1000) & 0xFFFFFFFF
        yaw = ned_yaw(p.heading)
        self._conn.mav.attitude_send(ms, 0.0, p.pitch, yaw, 0.0, 0.0, 0.0)
        depth = self.site.water_depth_m - p.z
        self._conn.mav.local_position_ned_send(ms, p.y, p.x, depth, 0.0, 0.0, 0.0)
        lat0 = math.radians(self.config.origin_lat_deg)
        lat = self.config.origin_lat_deg + math.degrees(p.y / EARTH_RADIUS_M)
        lon = self.config.origin_lon_deg + math.degrees(
            p.x / (EARTH_RADIUS_M * max(1e-6, math.cos(lat0)))
        )
        hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
        alt_mm = int(round(-depth * 1000))
        self._conn.mav.global_position_int_send(
            ms, int(round(lat * 1e7)), int(round(lon * 1e7)), alt_mm, alt_mm, 0, 0, 0, hdg
        )

    def _inputs(self, now: float) -> tuple[float, float, float]:
        """(yaw, pitch, surge) commands decoded from the held channels (neutral if stale)."""
        if now - self._last_override > self.config.pilot_timeout_s:
            self.channels = [PWM_NEUTRAL] * 8
        ch = self.channels
        cfg = self.config.pwm
        return (
            pwm_to_command(ch[ARDUSUB_CHANNELS["yaw"] - 1], "yaw", cfg),
            pwm_to_command(ch[ARDUSUB_CHANNELS["pitch"] - 1], "pitch", cfg),
            pwm_to_command(ch[ARDUSUB_CHANNELS["surge"] - 1], "surge", cfg),
        )

    def _physics(self, dt: float, now: float) -> None:
        cfg = self.config
        vc = cfg.vehicle
        with self._lock:
            yaw_c, pitch_c, surge_c = self._inputs(now)
            p = self.pose
            self.sim_time += dt
            if self.armed:
                per = dt / vc.period_s
                heading = (p.heading - yaw_c * math.radians(vc.actions.yaw_delta_deg) * per) % (
                    2 * math.pi
                )
                lim = math.radians(vc.max_pitch_deg)
                pitch = p.pitch + pitch_c * math.radians(vc.actions.pitch_delta_deg) * per
                pitch = float(np.clip(pitch, -lim, lim))
                turned = Pose(p.x, p.y, p.z, heading, pitch)
                speed = min(5.0, vc.speed_mps * surge_c / cfg.pwm.surge_command)
                if speed > 1e-6:
                    res = step(self.site, turned, HOLD, replace(vc, speed_mps=speed, period_s=dt))
                else:
                    xyz = np.array([[p.x, p.y, p.z]])
                    res = StepResult(turned, xyz, False, False)
                self.pose = res.pose
                self._accumulate(res, dt)
            self.trajectory.append(
                {
                    "t": self.sim_time,
                    "x": self.pose.x,
                    "y": self.pose.y,
                    "z": self.pose.z,
                    "heading": self.pose.heading,
                    "pitch": self.pose.pitch,
                    "armed": self.armed,
                    "yaw_c": yaw_c,
                    "pitch_c": pitch_c,
                    "surge_c": surge_c,
                }
            )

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

    site: str = "grid_world"
    sim: SimVehicleConfig = field(default_factory=SimVehicleConfig)
    duration_s: float | None = None
    trajectory: str | None = None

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
            "Ctrl-C stops\n"
        )
        stream.flush()
        end = math.inf if cfg.duration_s is None else time.monotonic() + cfg.duration_s
        try:
            while time.monotonic() < end:
                time.sleep(min(0.1, max(0.0, end - time.monotonic())))
        except KeyboardInterrupt:
            stream.write("sim-vehicle: interrupted\n")
    if cfg.trajectory:
        sim.save(cfg.trajectory)
    return sim.summary()
