"""The emulator behaves like the ArduSub firmware, and the driver asks and arms like an operator:
telemetry only on request, pre-arm refusals retried, ArduSub's mode names."""

import collections
import time

import pytest
from deploy_fakes import CAM, ground_station, loopback_sim
from pymavlink import mavutil

from uivnav.deploy.mavlink import MavlinkConfig, MavlinkVehicle
from uivnav.deploy.sim_vehicle import SimVehicle, SimVehicleConfig
from uivnav.errors import UivnavError

mav = mavutil.mavlink


@pytest.fixture
def gcs_port(udp_port):
    return udp_port


def count(conn, seconds):
    seen = collections.Counter()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_type() != "BAD_DATA":
            seen[msg.get_type()] += 1
    return seen


def test_streams_only_what_is_asked_for(half_ooi_site, gcs_port):
    with loopback_sim(half_ooi_site, gcs_port):
        gcs = ground_station(gcs_port)
        try:
            assert set(count(gcs, 1.2)) <= {"HEARTBEAT", "COMMAND_ACK", "STATUSTEXT"}
            gcs.mav.command_long_send(
                1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mav.MAVLINK_MSG_ID_ATTITUDE, 2e5,
                0, 0, 0, 0, 0,
            )  # fmt: skip
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
            assert ack.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL and ack.result == 0
            seen = count(gcs, 2.0)
            assert 6 <= seen["ATTITUDE"] <= 11 and "SYS_STATUS" not in seen  # 5 Hz, that one
            gcs.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_EXTENDED_STATUS, 4, 1)
            gcs.mav.command_long_send(
                1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mav.MAVLINK_MSG_ID_ATTITUDE, -1,
                0, 0, 0, 0, 0,
            )  # fmt: skip
            count(gcs, 0.3)  # let the requests land
            seen = count(gcs, 2.0)
            assert seen["ATTITUDE"] == 0 and 5 <= seen["SYS_STATUS"] <= 9
        finally:
            gcs.close()


def test_the_driver_asks_for_the_telemetry_it_reads(half_ooi_site, gcs_port):
    with loopback_sim(half_ooi_site, gcs_port):
        veh = MavlinkVehicle(
            MavlinkConfig(f"udpin:127.0.0.1:{gcs_port}", connect_timeout_s=3.0, stream_check_s=1.0)
        )
        with veh:
            time.sleep(1.2)  # past stream_check_s: every asked-for stream is judged
            status = veh.status()
    assert status.attitude is not None
    assert status.link_warnings == ("no DISTANCE_SENSOR: no downward rangefinder reported",)


def test_a_stream_that_never_comes_is_named(half_ooi_site, gcs_port):
    sim = SimVehicle(
        half_ooi_site,
        SimVehicleConfig(connection=f"udpout:127.0.0.1:{gcs_port}", frame_port=0, camera=CAM),
    )
    sim.telemetry._streams.pop("RC_CHANNELS")  # a firmware that cannot send it
    with sim:
        veh = MavlinkVehicle(
            MavlinkConfig(f"udpin:127.0.0.1:{gcs_port}", connect_timeout_s=3.0, stream_check_s=0.5)
        )
        with veh:
            time.sleep(0.7)
            warnings = veh.status().link_warnings
    assert (
        "no RC_CHANNELS from the vehicle although asked for: another ground station's override "
        "cannot be noticed"
    ) in warnings


def test_mode_and_arming_wait_for_the_vehicle_to_be_ready(half_ooi_site, gcs_port, caplog):
    with loopback_sim(half_ooi_site, gcs_port, prearm_s=4.0) as sim:
        veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{gcs_port}", connect_timeout_s=3.0))
        with veh:
            veh.set_mode("ALT_HOLD")
            veh.arm()
            assert sim.custom_mode == 2 and sim.armed and veh.status().armed
    assert "Mode change failed: ALT_HOLD need alt estimate; retrying" in caplog.text


def test_arming_gives_up_quoting_the_vehicle(half_ooi_site, gcs_port):
    with loopback_sim(half_ooi_site, gcs_port, prearm_s=60.0) as sim:
        veh = MavlinkVehicle(
            MavlinkConfig(f"udpin:127.0.0.1:{gcs_port}", connect_timeout_s=3.0, ready_timeout_s=1.5)
        )
        with veh:
            with pytest.raises(UivnavError) as err:
                veh.arm()
        assert not sim.armed
    assert str(err.value).startswith(
        "vehicle refused arming (MAV_RESULT 4): PreArm: Battery 1 unhealthy (2 tries in 1.5 s)"
    )


def test_ardusub_mode_names(half_ooi_site, gcs_port):
    with loopback_sim(half_ooi_site, gcs_port) as sim:
        veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{gcs_port}", connect_timeout_s=3.0))
        with veh:
            veh.set_mode("DEPTH_HOLD")  # what people call ArduSub's ALT_HOLD
            assert sim.custom_mode == 2
            veh.set_mode("SURFTRAK")  # mode 21, missing from pymavlink's table
            assert sim.custom_mode == 21
            with pytest.raises(UivnavError, match="unknown flight mode 'LOITER'"):
                veh.set_mode("LOITER")


def test_heartbeat_flags_are_ardusubs(half_ooi_site, gcs_port):
    with loopback_sim(half_ooi_site, gcs_port) as sim:
        gcs = ground_station(gcs_port)
        try:
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
            assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (12, 3, 81, 19)
            sim._set_armed(True)
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                if hb is not None and hb.base_mode & 128:
                    break
            assert hb.base_mode == 209 and hb.system_status == 4  # armed, MAV_STATE_ACTIVE
        finally:
            gcs.close()
