"""The forward sonar on a vehicle: a Blue Robotics Ping / Ping2 echosounder over the Ping protocol.

:class:`PingSonar` reads a real device with ``bluerobotics-ping`` (``brping.Ping1D``): serial
(``serial:/dev/ttyUSB0[:BAUD]``, 115200 by default) or UDP (``udp:HOST:PORT``, e.g. the Ping2 on
BlueOS's bridge, or ``uivnav sim-vehicle --sonar``). A background thread asks for
``distance_simple`` at ``rate_hz``; :meth:`PingSonar.read` gives the newest reading for the
safety layer (:mod:`uivnav.policy.shield`): metres, ``math.inf`` when the device answered with a
confidence below ``min_confidence`` (no target it trusts), or None when no answer came for
``timeout_s`` (a silent sonar: logged once, and the shield flies on the camera only).

:class:`PingServer` is the device side for the simulator: it answers the same requests on a UDP
port from a reading callback (``uivnav sim-vehicle --sonar udpin:HOST:PORT``), so the loopback
test runs the real reader against the real protocol.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from uivnav.errors import UivnavError

log = logging.getLogger(__name__)

DISTANCE_SIMPLE = 1211  # brping.definitions.PING1D_DISTANCE_SIMPLE
GENERAL_REQUEST = 6  # brping.definitions.COMMON_GENERAL_REQUEST


def _payloads() -> dict:
    from brping import definitions

    # the Ping1D messages: payload_dict_all maps id 1211 to another device's message
    return {**definitions.payload_dict_common, **definitions.payload_dict_ping1d}


def parse_spec(spec: str, kinds: tuple[str, ...]) -> tuple[str, str, int]:
    """``udp:HOST:PORT``, ``udpin:HOST:PORT`` (port 0: any free one) or
    ``serial:DEVICE[:BAUD]`` → (kind, host or device, port or baud)."""
    kind, _, rest = str(spec).partition(":")
    if kind not in kinds or not rest:
        raise UivnavError(f"sonar {spec!r} must be one of {', '.join(k + ':…' for k in kinds)}")
    if kind == "serial":
        device, _, baud = rest.partition(":")
        try:
            return kind, device, int(baud or 115200)
        except ValueError:
            raise UivnavError(f"sonar {spec!r}: baud rate {baud!r} is not a number") from None
    host, _, port = rest.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    low = 0 if kind == "udpin" else 1
    if not host or not low <= number < 65536:
        raise UivnavError(f"sonar {spec!r} needs HOST:PORT with a port in {low}..65535")
    return kind, host, number


@dataclass(frozen=True)
class PingConfig:
    """Where the device is and how it is polled."""

    spec: str = "udp:127.0.0.1:9090"
    rate_hz: float = 10.0
    timeout_s: float = 1.0
    min_confidence: int = 50

    def __post_init__(self) -> None:
        parse_spec(self.spec, ("udp", "serial"))
        if not (isinstance(self.rate_hz, (int, float)) and 0.1 <= self.rate_hz <= 50):
            raise UivnavError(f"sonar rate_hz must be in [0.1, 50], got {self.rate_hz!r}")
        if not (isinstance(self.timeout_s, (int, float)) and 0.05 <= self.timeout_s <= 60):
            raise UivnavError(f"sonar timeout_s must be in [0.05, 60], got {self.timeout_s!r}")
        if not (isinstance(self.min_confidence, int) and 0 <= self.min_confidence <= 100):
            raise UivnavError(f"sonar min_confidence must be 0..100, got {self.min_confidence!r}")


class PingSonar:
    """``with PingSonar(PingConfig(...)) as sonar: sonar.read()`` (see the module docstring)."""

    def __init__(self, config: PingConfig | None = None) -> None:
        self.config = config or PingConfig()
        self._latest: tuple[float, float] | None = None  # (monotonic time, metres or inf)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._device = None
        self.replies = 0
        self.silent_warned = False

    def __enter__(self) -> PingSonar:
        from brping import Ping1D

        kind, where, number = parse_spec(self.config.spec, ("udp", "serial"))
        device = Ping1D(payload_dict=_payloads())
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # brping prints what it opens
                if kind == "udp":
                    device.connect_udp(where, number)
                else:
                    device.connect_serial(where, number)
        except Exception as exc:
            raise UivnavError(f"cannot open sonar {self.config.spec!r}: {exc}") from None
        self._device = device
        self._thread = threading.Thread(target=self._poll, name="ping-sonar", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        iodev = getattr(self._device, "iodev", None)
        if iodev is not None:
            iodev.close()

    def _poll(self) -> None:
        period = 1.0 / self.config.rate_hz
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                data = self._device.get_distance_simple()
            except Exception as exc:  # a broken link reads as silence, never a crash
                log.debug("sonar request failed: %s", exc)
                data = None
            if data is not None:
                metres = data["distance"] / 1000.0
                if data["confidence"] < self.config.min_confidence:
                    metres = math.inf
                with self._lock:
                    self._latest = (time.monotonic(), metres)
                    self.replies += 1
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    def read(self) -> float | None:
        """The newest reading (metres or inf), or None when the device has been silent for
        ``timeout_s`` (warned once per silence)."""
        with self._lock:
            latest = self._latest
        if latest is None or time.monotonic() - latest[0] > self.config.timeout_s:
            if latest is not None and not self.silent_warned:
                log.warning("sonar %s is silent; the safety layer uses the camera only",
                            self.config.spec)  # fmt: skip
                self.silent_warned = True
            return None
        self.silent_warned = False
        return latest[1]


class PingServer:
    """A Ping1D device on a UDP port answering ``distance_simple`` from ``reading()``: metres
    → that distance at confidence 100; inf → distance 0 at confidence 0 (no target); None → no
    answer (a dropout)."""

    def __init__(self, spec: str, reading: Callable[[], float | None]) -> None:
        _, host, port = parse_spec(spec, ("udpin",))
        self.reading = reading
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise UivnavError(f"cannot serve the sonar on {spec!r}: {exc.strerror}") from None
        self._sock.settimeout(0.1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="ping-server", daemon=True)
        self.requests = 0

    @property
    def port(self) -> int:
        return int(self._sock.getsockname()[1])

    def start(self) -> PingServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._sock.close()

    def _serve(self) -> None:
        from brping import pingmessage

        payloads = _payloads()
        parsers: dict = {}
        while not self._stop.is_set():
            try:
                data, addr = self._sock.recvfrom(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            parser = parsers.setdefault(addr, pingmessage.PingParser(payloads))
            for b in data:
                if parser.parse_byte(b) != parser.NEW_MESSAGE:
                    continue
                msg = parser.rx_msg
                wanted = msg.message_id
                if wanted == GENERAL_REQUEST:
                    wanted = getattr(msg, "requested_id", None)
                if wanted != DISTANCE_SIMPLE:
                    continue
                self.requests += 1
                value = self.reading()
                if value is None:
                    continue
                reply = pingmessage.PingMessage(DISTANCE_SIMPLE, payload_dict=payloads)
                if math.isfinite(value):
                    reply.distance, reply.confidence = int(round(value * 1000.0)), 100
                else:
                    reply.distance, reply.confidence = 0, 0
                reply.pack_msg_data()
                self._sock.sendto(bytes(reply.msg_data), addr)
