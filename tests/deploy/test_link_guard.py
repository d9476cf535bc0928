"""The MAVLink link talks to the vehicle only: pinning, foreign floods, signing."""

import hashlib
import socket
import subprocess
import sys
import threading
import time

import pytest
from deploy_fakes import free_port
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from uivnav.deploy.link_guard import load_signing_key
from uivnav.deploy.mavlink import MavlinkConfig, MavlinkVehicle
from uivnav.deploy.pwm import PwmCommand
from uivnav.deploy.sim_vehicle import SimVehicle, SimVehicleConfig
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig

mav = mavutil.mavlink


def wait_for(condition, timeout_s: float = 5.0) -> bool:
    """Poll ``condition`` until it holds or ``timeout_s`` passes (no fixed sleeps)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def emulator(site, connection: str, **options) -> SimVehicle:
    cfg = SimVehicleConfig(
        connection=connection, frame_port=0, camera=CameraConfig(width=32, height=24), **options
    )
    return SimVehicle(site, cfg)


class Sender:
    """A MAVLink encoder on a UDP socket of its own: another station on the network."""

    def __init__(self, system: int, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.target = None
        self.enc = mav.MAVLink(self, srcSystem=system, srcComponent=1)
        if key is not None:
            self.enc.signing.secret_key = key
            self.enc.signing.sign_outgoing = True
            self.enc.signing.timestamp = int((time.time() - 1420070400) * 1e5)

    def write(self, buf) -> None:
        self.sock.sendto(bytes(buf), self.target)

    def received(self) -> int:
        n = 0
        while True:
            try:
                self.sock.recvfrom(65535)
            except BlockingIOError:
                return n
            n += 1

    def close(self) -> None:
        self.sock.close()


def key_file(tmp_path, passphrase: str = "reef survey 7"):
    path = tmp_path / "signing.key"
    path.write_text(passphrase + "\n")
    path.chmod(0o600)
    return path


FLOODER = """
import socket, sys, time
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

port, seconds, hz = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
sock.setblocking(False)
target = ("127.0.0.1", port)


class Out:
    def write(self, buf):
        sock.sendto(bytes(buf), target)


enc = mav.MAVLink(Out(), srcSystem=1, srcComponent=1)  # posing as the vehicle
rng = np.random.default_rng(0)
print(sock.getsockname()[1], flush=True)
sys.stdin.readline()  # go
received = sent = 0
t0 = time.monotonic()
while time.monotonic() - t0 < seconds:
    sock.sendto(rng.bytes(int(rng.integers(1, 280))), target)
    enc.heartbeat_send(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 19, 3)
    enc.rc_channels_send(0, 18, *([1900] * 18), 255)
    sent += 3
    while True:
        try:
            sock.recvfrom(65535)
        except BlockingIOError:
            break
        received += 1
    time.sleep(max(0.0, t0 + sent / hz - time.monotonic()))
print(sent, received, flush=True)
"""


def test_flood_from_a_second_port_reaches_nothing_and_the_vehicle_gets_every_command(
    half_ooi_site,
):
    port = free_port()
    flooder = subprocess.Popen(
        [sys.executable, "-c", FLOODER, str(port), "4", "3000"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        flooder_port = int(flooder.stdout.readline())
        with emulator(half_ooi_site, f"udpout:127.0.0.1:{port}") as sim:
            veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{port}", connect_timeout_s=3.0))
            with veh:
                flooder.stdin.write("go\n")
                flooder.stdin.flush()
                veh.set_mode("ALT_HOLD")
                veh.arm()
                for yaw in (1600, 1400, 1550, 1450, 1500):
                    veh.send_pwm(PwmCommand(yaw=yaw))
                    assert wait_for(lambda y=yaw: sim.channels[3] == y)
                assert wait_for(lambda: veh.status().foreign_packets > 1000)
                status = veh.status()
            assert wait_for(lambda: sim.overrides_received == veh.overrides_sent, 2.0), (
                sim.overrides_received,
                veh.overrides_sent,
            )
        sent, received = map(int, flooder.communicate(timeout=30)[0].split())
    finally:
        flooder.kill()
    assert sent > 1000 and received == 0  # not one override, heartbeat or command
    assert status.armed and status.heartbeat_age_s < 1.5 and status.foreign_rc == ""
    warned = f"ignoring MAVLink from other addresses (first 127.0.0.1:{flooder_port}): the link"
    assert sum(w.startswith("ignoring") for w in status.link_warnings) == 1
    assert warned in " ".join(status.link_warnings)
    assert any("not followed" in w for w in status.link_warnings)


def test_a_new_vehicle_address_is_a_lost_link_not_a_hand_over(half_ooi_site):
    port = free_port()
    first = emulator(half_ooi_site, f"udpout:127.0.0.1:{port}").start()
    second = None
    try:
        veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{port}", connect_timeout_s=3.0))
        with veh:
            veh.send_pwm(PwmCommand(yaw=1600))
            first.stop()  # the vehicle goes away and comes back from another address
            second = emulator(half_ooi_site, f"udpout:127.0.0.1:{port}").start()
            assert wait_for(lambda: veh.status().heartbeat_age_s > 2.0)
            assert any("not followed" in w for w in veh.status().link_warnings)
            assert second.overrides_received == 0 and not second.gcs_seen
    finally:
        first.stop()
        if second is not None:
            second.stop()


def test_signed_link_flies_and_refuses_an_unsigned_sender(half_ooi_site, tmp_path):
    key_path = key_file(tmp_path)
    port = free_port()
    with emulator(half_ooi_site, f"udpin:127.0.0.1:{port}", signing_key=str(key_path)) as sim:
        stranger = Sender(system=255)  # the ground-station id the vehicle obeys, no key
        stranger.target = ("127.0.0.1", port)
        for _ in range(20):
            stranger.enc.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            stranger.enc.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, *[0] * 6)
            stranger.enc.rc_channels_override_send(1, 1, 1500, 1500, 1500, 1900, *[65535] * 4)
        refused = sim._conn.mav.signing
        assert wait_for(lambda: refused.reject_count >= 60)  # every one of the stranger's
        assert not sim.armed and sim.overrides_received == 0 and not sim.gcs_seen
        signed = MavlinkVehicle(
            MavlinkConfig(f"udpout:127.0.0.1:{port}", signing_key=str(key_path))
        )
        with signed:
            signed.set_mode("ALT_HOLD")
            signed.arm()
            signed.send_pwm(PwmCommand(yaw=1600))
            assert wait_for(lambda: sim.channels[3] == 1600)
        assert wait_for(lambda: sim.overrides_received == signed.overrides_sent, 2.0)
        stranger.close()


def test_deploy_with_a_key_refuses_an_unsigned_vehicle(half_ooi_site, tmp_path):
    port = free_port()
    with emulator(half_ooi_site, f"udpout:127.0.0.1:{port}"):
        veh = MavlinkVehicle(
            MavlinkConfig(
                f"udpin:127.0.0.1:{port}",
                connect_timeout_s=1.5,
                signing_key=str(key_file(tmp_path)),
            )
        )
        with pytest.raises(UivnavError, match="packets refused: unsigned or signed with another"):
            veh.connect()


def test_an_unsigned_ground_station_cannot_command_a_signed_vehicle(half_ooi_site, tmp_path):
    port = free_port()
    with emulator(half_ooi_site, f"udpin:127.0.0.1:{port}", signing_key=str(key_file(tmp_path))):
        veh = MavlinkVehicle(MavlinkConfig(f"udpout:127.0.0.1:{port}", command_timeout_s=0.5))
        with veh:  # the vehicle's signed heartbeats are readable without the key
            with pytest.raises(UivnavError, match="did not confirm mode ALT_HOLD"):
                veh.set_mode("ALT_HOLD")


def test_signing_key_file_is_the_mavproxy_passphrase(tmp_path):
    assert load_signing_key(key_file(tmp_path, "abc")) == hashlib.sha256(b"abc").digest()
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    empty.chmod(0o600)
    with pytest.raises(UivnavError, match="is empty"):
        load_signing_key(empty)
    with pytest.raises(UivnavError, match="does not exist"):
        load_signing_key(tmp_path / "missing.key")
    loose = key_file(tmp_path, "abc")
    loose.chmod(0o644)
    with pytest.raises(UivnavError, match="can be read by other users"):
        load_signing_key(loose)


def test_config_refuses_a_bad_system_id():
    for bad in (0, 256, True):
        with pytest.raises(UivnavError, match="vehicle_system must be 1..255"):
            MavlinkConfig(vehicle_system=bad)


@pytest.fixture(scope="module")
def pinned_pair():
    """A connected vehicle driver and the fake autopilot socket it is pinned to."""
    port = free_port()
    autopilot = Sender(system=1)
    autopilot.target = ("127.0.0.1", port)
    veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{port}", connect_timeout_s=3.0))
    stop = threading.Event()

    def beat():
        while not stop.wait(0.1):
            autopilot.enc.heartbeat_send(
                mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 19, 3
            )

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    veh.connect()
    stranger = Sender(system=1)
    stranger.target = autopilot.target
    yield veh, autopilot, stranger
    stop.set()
    thread.join(timeout=2.0)
    veh.disconnect()
    autopilot.close()
    stranger.close()


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=8), st.booleans())
def test_fuzzed_bytes_on_deploys_port_never_break_the_link(pinned_pair, datagrams, from_vehicle):
    veh, autopilot, stranger = pinned_pair
    sender = autopilot if from_vehicle else stranger
    for data in datagrams:
        sender.sock.sendto(data, autopilot.target)
    assert veh._thread is not None and veh._thread.is_alive()
    assert wait_for(lambda: veh.status().heartbeat_age_s < 0.5, 2.0)  # the link still reads
