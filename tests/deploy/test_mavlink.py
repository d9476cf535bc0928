import socket
import time

import pytest
from deploy_fakes import free_port

from uivnav.actions import Action
from uivnav.deploy.mavlink import (
    ARDUSUB_CHANNELS,
    MavlinkConfig,
    MavlinkVehicle,
    override_channels,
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
        pwm = veh.send_action(Action(6, 0), PwmConfig())
        assert pwm == action_to_pwm(Action(6, 0), PwmConfig())
        deadline = time.monotonic() + 2.0
        while sim.channels[3] != pwm.yaw and time.monotonic() < deadline:
            time.sleep(0.02)
        assert sim.channels[:6] == [pwm.pitch, 1500, pwm.heave, pwm.yaw, pwm.surge, 1500]
        time.sleep(0.3)
        st = veh.status()
        assert st.attitude is not None and st.position is not None
        with pytest.raises(UivnavError, match="unknown flight mode 'WARP'"):
            veh.set_mode("WARP")
        h0 = sim.pose.heading
        time.sleep(0.4)
        assert sim.pose.heading > h0  # class 6 turns left = counter-clockwise
    # leaving the context: neutral, disarmed, override released
    deadline = time.monotonic() + 2.0
    while sim.armed and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not sim.armed
    assert sim.channels[:6] == [1500] * 6


def test_heartbeat_loss_is_seen(sim):
    veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{sim.gcs_port}", connect_timeout_s=3.0))
    with veh:
        assert veh.status().heartbeat_age_s < 1.5
        sim.cut_link()
        time.sleep(1.6)
        assert veh.status().heartbeat_age_s > 1.5
        sim.cut_link(False)
