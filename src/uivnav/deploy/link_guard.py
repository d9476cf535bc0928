"""UDP MAVLink links that talk to the vehicle only, and MAVLink 2 signing keys.

pymavlink's ``udpin`` link answers every address that ever sent it a datagram, and its
``udpout`` link parses datagrams from anyone: a stray or hostile sender on the tether's network
would receive our RC overrides and could feed us telemetry. :class:`GuardedUdp` pins the link to
one peer — for ``udpin`` the first whose datagram holds a HEARTBEAT of the expected vehicle
(:func:`is_vehicle_heartbeat`: an ArduPilot submarine with the expected system id, correctly
signed when the link is signed), for ``udpout`` the address we send to — and never sends to, or
parses a byte from, any other address. Foreign datagrams are counted and dropped unparsed, so a
flood costs about one ``recvfrom`` each (a foreign datagram is parsed only when it starts like a
MAVLink packet's, and at most every :data:`FOREIGN_PARSE_S`) and delays the vehicle's packets
little. A HEARTBEAT of the
vehicle from another address is recorded, not followed: if the vehicle moves, the pinned peer
falls silent and the deploy loop's lost-link failsafe acts (no hand-over to whoever speaks next).

Signing keys (:func:`load_signing_key`) are read from a file holding the passphrase, turned into
the 32-byte key with SHA-256 exactly as MAVProxy's ``signing setup PASSPHRASE`` and QGC do, so
one passphrase serves the vehicle, the ground station and us.
"""

from __future__ import annotations

import errno
import hashlib
import os
import socket
import stat
import time
from pathlib import Path

from pymavlink import mavutil

from uivnav.errors import UivnavError

DRAIN_PER_CALL = 4096
"""Foreign datagrams dropped per ``recv`` call at most before yielding to the caller."""
FOREIGN_PARSE_S = 0.2
"""A foreign datagram is looked into for the vehicle's HEARTBEAT at most this often."""
RECEIVE_BUFFER_BYTES = 4 << 20  # SO_RCVBUF asked for (the kernel may cap it)


_MAVLINK_MAGIC = (0xFD, 0xFE)  # the first byte of a MAVLink 2 / MAVLink 1 packet


def _looks_like_mavlink(data: bytes) -> bool:
    return bool(data) and data[0] in _MAVLINK_MAGIC


def is_vehicle_heartbeat(msg, system_id: int) -> bool:
    """An ArduPilot submarine's HEARTBEAT from ``system_id`` (what deploy flies)."""
    m = mavutil.mavlink
    return (
        msg is not None
        and msg.get_type() == "HEARTBEAT"
        and msg.get_srcSystem() == system_id
        and int(msg.type) == m.MAV_TYPE_SUBMARINE
        and int(msg.autopilot) == m.MAV_AUTOPILOT_ARDUPILOTMEGA
    )


def refuse_unsigned(_mav, _msg_id: int) -> bool:
    """pymavlink's unsigned-packet callback: refuse every one (and so count it as refused)."""
    return False


def sign(conn, key: bytes) -> None:
    """Sign everything ``conn`` sends with ``key``; refuse unsigned or wrongly signed packets."""
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=refuse_unsigned)


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key of the passphrase in ``path`` (SHA-256, as MAVProxy)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii")
    except FileNotFoundError:
        raise UivnavError(f"signing key file {str(p)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UivnavError(f"cannot read signing key file {str(p)!r}: {exc}") from None
    passphrase = text.strip("\r\n")
    if not passphrase:
        raise UivnavError(f"signing key file {str(p)!r} is empty (it holds the passphrase)")
    if os.name == "posix" and p.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise UivnavError(f"signing key file {str(p)!r} can be read by other users; chmod 600 {p}")
    return hashlib.sha256(passphrase.encode("ascii")).digest()


class GuardedUdp(mavutil.mavudp):
    """A pymavlink UDP link pinned to one peer (see the module docstring).

    ``input=True`` (``udpin``): no peer until a vehicle HEARTBEAT arrives; nothing is sent
    before. ``input=False`` (``udpout``): the peer is the destination from the start.
    """

    def __init__(self, device: str, input: bool, system_id: int, **kwargs) -> None:
        super().__init__(device, input=input, **kwargs)
        self.system_id = system_id
        self.peer: tuple[str, int] | None = None
        if not input:
            host, port = self.destination_addr
            self.peer = (socket.gethostbyname(host), port)
        self.foreign_datagrams = 0
        self.foreign_peer: tuple[str, int] | None = None  # the first foreign sender
        self.vehicle_elsewhere: tuple[tuple[str, int], float] | None = None  # (address, when)
        self._scratch = mavutil.mavlink.MAVLink(None)
        self._scratch.robust_parsing = True
        self._foreign_parsed_at = -FOREIGN_PARSE_S
        try:
            self.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except OSError:
            pass  # the default buffer still works; a flood then drops sooner

    def recv(self, n=None):
        for _ in range(DRAIN_PER_CALL):
            try:
                data, addr = self.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return ""
                raise
            if self.peer is None and self._holds_vehicle_heartbeat(data):
                self.peer = addr
            if addr == self.peer:
                return data
            if self.peer is None:
                continue  # before the vehicle is heard nobody is foreign yet: dropped
            self.foreign_datagrams += 1
            self.foreign_peer = self.foreign_peer or addr
            now = time.monotonic()
            if now - self._foreign_parsed_at >= FOREIGN_PARSE_S and _looks_like_mavlink(data):
                self._foreign_parsed_at = now  # garbage does not use up the look
                if self._holds_vehicle_heartbeat(data):
                    self.vehicle_elsewhere = (addr, now)
        return ""

    def write(self, buf) -> None:
        if self.peer is None:
            return  # nobody to talk to yet: nothing leaves before the vehicle is heard
        try:
            self.port.sendto(buf, self.peer)
        except OSError:
            pass  # as pymavlink: a transient send error is not fatal; the heartbeat age tells

    @property
    def refused_before_pinning(self) -> int:
        """Packets refused for their signature where a datagram was looked into for the
        vehicle's HEARTBEAT (before pinning, and a foreign one now and then after)."""
        return int(self._scratch.signing.reject_count)

    def _holds_vehicle_heartbeat(self, data: bytes) -> bool:
        """Whether ``data`` (one datagram) holds the vehicle's HEARTBEAT, signature checked
        with the link's key on a parser of its own (its replay window is not the link's)."""
        if not _looks_like_mavlink(data):
            return False
        signing = self.mav.signing
        scratch = self._scratch
        scratch.buf, scratch.buf_index = bytearray(), 0  # this datagram alone
        scratch.signing.secret_key = signing.secret_key
        scratch.signing.allow_unsigned_callback = signing.allow_unsigned_callback
        # the link's clock: pymavlink refuses a new stream's packet over 60 s older than it,
        # so a captured heartbeat replayed later cannot pin the link
        scratch.signing.timestamp = max(scratch.signing.timestamp, signing.timestamp)
        try:
            messages = scratch.parse_buffer(data) or []
        except mavutil.mavlink.MAVError:
            return False
        return any(is_vehicle_heartbeat(m, self.system_id) for m in messages)
