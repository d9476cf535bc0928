import math
import os
import re
import select
import socket
import threading
import time
import tty

import pytest
from deploy_fakes import free_port

from uivnav.actions import Action
from uivnav.deploy.mavlink import (
    ARDUSUB_CHANNELS,
    Link,
    MavlinkConfig,
    MavlinkVehicle,
    override_channels,
    parse_link,
    release_channels,
)
from uivnav.deploy.pwm import PwmCommand, PwmConfig, action_to_pwm
from uivnav.deploy.sim_vehicle import SimVehicle, SimVehicleConfig
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig


def test_ardusub_channel_map():
    ch = override_channels(PwmCommand(pitch=1601, yaw=1402, surge=1703, heave=1304))
    assert ch == [1601, 1500, 1304, 1402, 1703, 1500, 65535, 65535]
    assert ARDUSUB_CHANNELS == {
        "pitch": 1, "roll": 2, "heave": 3, "yaw": 4, "surge": 5, "lateral": 6
    }  # fmt: skip
    assert release_channels() == [0, 0, 0, 0, 0, 0, 65535, 65535]


@pytest.mark.parametrize("conn", ["bogus", "http://127.0.0.1:1", ""])
def test_bad_connection_strings(conn):
    with pytest.raises(UivnavError, match="must start with"):
        MavlinkConfig(connection=conn)


def test_unreachable_vehicle_errors_before_anything(udp_port):
    veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{udp_port}", connect_timeout_s=0.5))
    t0 = time.monotonic()
    with pytest.raises(UivnavError, match="no vehicle heartbeat"):
        veh.connect()
    assert time.monotonic() - t0 < 3.0
    assert not veh.status().connected


def test_refused_tcp_is_a_clear_error():
    port = free_port(socket.SOCK_STREAM)
    veh = MavlinkVehicle(MavlinkConfig(f"tcp:127.0.0.1:{port}", connect_timeout_s=0.5))
    with pytest.raises(UivnavError, match="cannot open MAVLink connection|no vehicle heartbeat"):
        veh.connect()


@pytest.fixture
def sim(half_ooi_site, udp_port):
    cfg = SimVehicleConfig(
        connection=f"udpout:127.0.0.1:{udp_port}",
        frame_port=0,
        camera=CameraConfig(width=32, height=24),
        time_scale=5.0,
    )
    with SimVehicle(half_ooi_site, cfg) as s:
        s.gcs_port = udp_port
        yield s


def test_driver_against_the_emulator(sim):
    veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{sim.gcs_port}", connect_timeout_s=3.0))
    with veh:
        st = veh.status()
        assert st.connected and st.mode == "MANUAL" and not st.armed
        assert st.heartbeat_age_s < 1.5
        veh.set_mode("ALT_HOLD")
        assert sim.custom_mode == 2
        veh.arm()
        assert sim.armed and veh.status().armed
        time.sleep(0.3)  # an ATTITUDE to close the heading on
        h0 = sim.pose.heading
        pwm = veh.send_action(Action(6, 0), PwmConfig(), 2.0)  # 15° left, 15° up
        # ArduSub's terms: yaw a rate to the left, the standard frame's pitch as a climb
        assert pwm.yaw < 1500 and pwm.pitch == 1500 and pwm.heave > 1500
        assert pwm.surge == action_to_pwm(Action(6, 0), PwmConfig()).surge
        deadline = time.monotonic() + 2.0
        while sim.channels[2] != pwm.heave and time.monotonic() < deadline:
            time.sleep(0.02)
        assert sim.channels[:6][1:3] == [1500, pwm.heave] and sim.channels[4] == pwm.surge
        time.sleep(0.3)
        st = veh.status()
        assert st.attitude is not None
        assert st.position is None  # a BlueROV2 without GPS or DVL reports none
        with pytest.raises(UivnavError, match="unknown flight mode 'WARP'"):
            veh.set_mode("WARP")
        # class 6 turns left (counter-clockwise) by its 15°, closed on ATTITUDE
        turned = lambda: math.degrees(math.remainder(sim.pose.heading - h0, 2 * math.pi))  # noqa: E731
        deadline = time.monotonic() + 3.0
        while abs(turned() - 15.0) > 2.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert turned() == pytest.approx(15.0, abs=2.0)
    # leaving the context: neutral, disarmed, override released
    deadline = time.monotonic() + 2.0
    while sim.armed and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not sim.armed
    assert sim.channels[:6] == [1500] * 6


def test_heartbeat_loss_is_seen_and_a_stale_attitude_is_dropped(sim):
    veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{sim.gcs_port}", connect_timeout_s=3.0))
    with veh:
        time.sleep(0.3)
        assert veh.status().heartbeat_age_s < 1.5
        assert veh.status().attitude is not None
        sim.cut_link()
        time.sleep(1.6)
        assert veh.status().heartbeat_age_s > 1.5
        assert veh.status().attitude is None  # older than attitude_max_age_s (1 s)
        sim.cut_link(False)


@pytest.mark.parametrize(
    "conn, message",
    [
        ("udpin:127.0.0.1:99999", "port 99999 is out of range 1..65535"),
        ("udpin:0.0.0.0:70000", "port 70000 is out of range 1..65535"),
        ("udpout:127.0.0.1:99999", "port 99999 is out of range 1..65535"),
        ("tcp:127.0.0.1:0", "port 0 is out of range 1..65535"),
        ("udpin:127.0.0.1", "must be udpin:HOST:PORT"),
        ("udpout:127.0.0.1:x", "must be udpout:HOST:PORT"),
        ("udpout::14550", "needs a host to send to"),
        ("/dev/ttyACM0,fast", "DEVICE[,BAUD]"),
        ("/dev/", "DEVICE[,BAUD]"),
    ],
)
def test_connection_strings_are_checked_before_anything_opens(conn, message):
    with pytest.raises(UivnavError, match=re.escape(message)):
        MavlinkConfig(connection=conn)


def test_links_parse():
    assert parse_link("udpin:0.0.0.0:14550") == Link(
        "udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550
    )
    serial_link = parse_link("/dev/serial/by-id/usb-ArduPilot_Pixhawk1-if00,57600")
    assert serial_link.kind == "serial" and serial_link.baud == 57600
    assert serial_link.device == "/dev/serial/by-id/usb-ArduPilot_Pixhawk1-if00"
    assert parse_link("/dev/ttyACM0").baud == 115200
    with pytest.raises(UivnavError, match="serial links are not supported here"):
        parse_link("/dev/ttyACM0", kinds=("udpin",))


def test_unresolvable_host_is_a_clear_error_before_connecting():
    veh = MavlinkVehicle(MavlinkConfig("udpout:nohost.invalid:1", connect_timeout_s=0.5))
    t0 = time.monotonic()
    with pytest.raises(UivnavError, match="cannot resolve host 'nohost.invalid'"):
        veh.connect()
    assert time.monotonic() - t0 < 0.5  # up front, not after the heartbeat wait
    assert not veh.status().connected


@pytest.mark.parametrize("device", ["/dev/ttyACM0", "/dev/serial/by-id/usb-Not_Plugged_In-if00"])
def test_missing_serial_device_is_a_one_line_error(device):
    if os.path.exists(device):
        pytest.skip(f"{device} exists on this machine")
    veh = MavlinkVehicle(MavlinkConfig(device, connect_timeout_s=0.5))
    with pytest.raises(UivnavError, match=f"serial device {re.escape(device)} does not exist"):
        veh.connect()


def test_serial_link_talks_to_an_autopilot_on_a_pty():
    """A pseudo-terminal stands in for /dev/ttyACM0: pyserial opens its /dev/pts/N end, a fake
    ArduSub writes HEARTBEATs into the other end and reads our GCS heartbeat back."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    pytest.importorskip("serial", reason="pyserial is a dependency of uivnav")
    master, slave = os.openpty()
    tty.setraw(slave)  # a serial line: no echo, no line editing
    device = os.ttyname(slave)
    stop = threading.Event()
    got = []

    class FdFile:
        def write(self, buf):
            os.write(master, buf)

    def autopilot():
        enc = mav.MAVLink(FdFile(), srcSystem=1, srcComponent=1)
        parser = mav.MAVLink(None)
        parser.robust_parsing = True
        while not stop.is_set():
            enc.heartbeat_send(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 65, 19, 3)
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                for msg in parser.parse_buffer(os.read(master, 4096)) or []:
                    got.append(msg.get_type())

    thread = threading.Thread(target=autopilot, daemon=True)
    thread.start()
    try:
        veh = MavlinkVehicle(MavlinkConfig(f"{device},57600", connect_timeout_s=3.0))
        with veh:
            st = veh.status()
            assert st.connected and st.mode == "MANUAL" and st.heartbeat_age_s < 1.0
            deadline = time.monotonic() + 2.0
            while "HEARTBEAT" not in got and time.monotonic() < deadline:
                time.sleep(0.05)
            assert "HEARTBEAT" in got  # our GCS heartbeat went out over the serial link
    finally:
        stop.set()
        thread.join(timeout=2.0)
        os.close(master)
        os.close(slave)


def test_foreign_rc_needs_to_persist_and_our_recent_commands_are_ours():
    veh = MavlinkVehicle(MavlinkConfig(rc_grace_s=0.1, rc_settle_s=0.3))
    veh._check_rc([1500, 1500, 1500, 1700, 1500, 1500, 1500, 1500])
    assert veh.status().foreign_rc == ""  # not commanding: the pilot's business
    veh.send_pwm(PwmCommand.neutral())
    veh.send_pwm(PwmCommand(yaw=1700))
    veh._check_rc(override_channels(PwmCommand.neutral()))  # the vehicle has not caught up
    veh._check_rc(override_channels(PwmCommand(yaw=1700)))
    assert veh.status().foreign_rc == ""
    other = override_channels(PwmCommand(yaw=1700, surge=1300))
    veh._check_rc(other)
    assert veh.status().foreign_rc == ""  # one sample is no ground station yet
    time.sleep(0.15)
    veh._check_rc(other)
    assert veh.status().foreign_rc == (
        "another ground station is overriding RC: RC channel 5 (surge) reads 1300 µs, "
        "we send 1500 µs"
    )
    veh.release()
    assert veh.status().foreign_rc == ""
