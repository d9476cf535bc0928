"""sim-vehicle as a ground station sees it: ArduSub's telemetry streams and rates, parameters,
STATUSTEXT, whose RC override it obeys; and the deploy loop noticing a second ground station."""

import collections
import threading
import time

import pytest
from deploy_fakes import CAM, Events, ground_station, loopback_sim

from uivnav.deploy.loop import DeployLoop, HoldNavigator, LoopConfig
from uivnav.deploy.mavlink import MavlinkConfig, MavlinkVehicle
from uivnav.deploy.pwm import PwmCommand
from uivnav.deploy.sim_vehicle import (
    SimVehicle,
    SimVehicleConfig,
    TelemetryScheduler,
    vectored_outputs,
    water_pressure_hpa,
)
from uivnav.deploy.sources import SimFrameSource
from uivnav.errors import UivnavError


@pytest.fixture
def sim(half_ooi_site, udp_port):
    # ArduSub's post-2024 defaults: telemetry streams from boot without being asked
    with loopback_sim(
        half_ooi_site,
        udp_port,
        time_scale=5.0,
        pilot_timeout_s=0.5,
        stream_defaults=True,
        position_source=True,  # a GPS or DVL: positions are streamed
    ) as s:
        yield s


@pytest.fixture
def gcs(sim):
    conn = ground_station(sim.gcs_port)
    yield conn
    conn.close()


def collect(conn, seconds, until=None):
    """Messages received for ``seconds`` (or until ``until(msgs)`` is true), by type."""
    msgs = collections.defaultdict(list)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_type() != "BAD_DATA":
            msgs[msg.get_type()].append(msg)
            if until is not None and until(msgs):
                break
    return msgs


def test_streams_ardusub_telemetry_at_its_rates(sim, gcs):
    seconds = 3.0
    msgs = collect(gcs, seconds)
    want_hz = {
        "HEARTBEAT": 1,
        "SYS_STATUS": 2,
        "RC_CHANNELS": 2,
        "SERVO_OUTPUT_RAW": 2,
        "SCALED_PRESSURE": 2,
        "GLOBAL_POSITION_INT": 3,
        "LOCAL_POSITION_NED": 3,
        "ATTITUDE": 10,
        "VFR_HUD": 10,
    }
    assert sim.telemetry.rates == {k: float(v) for k, v in want_hz.items()}
    for kind, hz in want_hz.items():
        n = len(msgs[kind])
        # no catch-up bursts: at most one more than the rate allows; a loaded machine may lag
        assert 0.6 * hz * seconds - 1 <= n <= hz * seconds + 1, (kind, n)
    status = msgs["SYS_STATUS"][-1]
    assert status.get_msgbuf()[0] == 0xFD  # MAVLink 2 on the wire, as ArduSub sends
    assert type(status).__module__ == "pymavlink.dialects.v20.ardupilotmega"
    assert 13_600 <= status.voltage_battery <= 16_800  # mV
    assert status.current_battery == 100  # cA: 1 A idle, disarmed
    assert status.battery_remaining == 100
    depth = sim.site.water_depth_m - sim.pose.z
    pressure = msgs["SCALED_PRESSURE"][-1]
    assert pressure.press_abs == pytest.approx(water_pressure_hpa(depth, 1.024), abs=0.01)
    assert pressure.press_abs == pytest.approx(1013.25 + 1.024 * 98.0665 * depth, abs=0.01)
    hud = msgs["VFR_HUD"][-1]
    assert hud.alt == pytest.approx(-depth, abs=1e-3) and hud.throttle == 50
    assert msgs["SERVO_OUTPUT_RAW"][-1].servo1_raw == 1500  # disarmed: thrusters neutral
    rc = msgs["RC_CHANNELS"][-1]
    assert rc.chancount == 8 and [rc.chan1_raw, rc.chan5_raw, rc.chan9_raw] == [1500, 1500, 65535]


def test_rc_override_from_its_gcs_shows_in_rc_channels_and_servo_output(sim, gcs):
    from pymavlink import mavutil

    gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm
    other = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{sim._conn.port.getsockname()[1]}", source_system=42
    )
    other.mav.rc_channels_override_send(1, 1, 1500, 1500, 1500, 1100, 1500, 1500, 0, 0)
    time.sleep(0.2)
    assert sim.channels[3] == 1500  # system 42 is not SYSID_MYGCS: ignored, as ArduSub does
    other.close()
    gcs.mav.rc_channels_override_send(1, 1, 65535, 65535, 65535, 1700, 1600, 65535, 0, 0)

    def seen(msgs):
        return any(m.chan4_raw == 1700 for m in msgs["RC_CHANNELS"]) and any(
            m.servo1_raw != 1500 for m in msgs["SERVO_OUTPUT_RAW"]
        )

    msgs = collect(gcs, 3.0, until=seen)
    assert seen(msgs)
    rc = [m for m in msgs["RC_CHANNELS"] if m.chan4_raw == 1700][-1]
    assert rc.chan5_raw == 1600
    servo = [m for m in msgs["SERVO_OUTPUT_RAW"] if m.servo1_raw != 1500][-1]
    expected = [
        round(1500 + 400 * o) for o in vectored_outputs([1500, 1500, 1500, 1700, 1600, 1500])
    ]
    got = [servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw]
    assert got == expected[:4] and [servo.servo5_raw, servo.servo6_raw] == [1500, 1500]
    assert msgs["SYS_STATUS"][-1].current_battery > 100  # the thrusters draw current
    gcs.mav.rc_channels_override_send(1, 1, 65535, 65535, 65535, 1700, 1600, 65535, 0, 0)
    later = collect(gcs, 0.4)  # within the 0.5 s pilot timeout: flying and turning
    hud, att = later["VFR_HUD"][-1], later["ATTITUDE"][-1]
    assert hud.groundspeed > 0.1 and att.yawspeed > 0.01  # yaw 1700 µs: clockwise, as ArduSub


def test_vectored_frame_mix():
    neutral = [1500] * 8
    assert vectored_outputs(neutral) == [0.0] * 6
    yaw = vectored_outputs([1500, 1500, 1500, 1700, 1500, 1500, 1500, 1500])
    assert yaw == [0.5, -0.5, -0.5, 0.5, 0.0, 0.0]
    full = vectored_outputs([1500, 1500, 1500, 1900, 1900, 1500, 1500, 1500])
    assert max(abs(o) for o in full) == 1.0 and full[0] == 0.0  # yaw and surge cancel on m1


def test_battery_drains_under_thrust(half_ooi_site):
    sim = SimVehicle(half_ooi_site, SimVehicleConfig(frame_port=0, camera=CAM))
    v0, a0, left0 = sim.battery()
    sim.armed = True
    sim.channels[4] = 1900  # full surge
    sim._last_override = now = time.monotonic()
    sim._physics(60.0, now)
    v1, a1, left1 = sim.battery()
    assert a0 == 1.0 and a1 == pytest.approx(1.0 + 4 * 15.0 * 1.0**1.5)
    assert left1 == pytest.approx(100.0 * (1 - 61.0 * 60 / 3.6 / 18000.0))
    assert v1 < v0 and 0 < left1 < left0


def test_answers_parameter_requests(sim, gcs):
    params = sim.parameters()
    assert 25 <= len(params) <= 45
    gcs.mav.param_request_list_send(1, 1)
    msgs = collect(gcs, 3.0, until=lambda m: len(m["PARAM_VALUE"]) >= len(params))
    values = msgs["PARAM_VALUE"]
    assert {v.param_count for v in values} == {len(params)}
    assert sorted(v.param_index for v in values) == list(range(len(params)))
    got = {v.param_id: v.param_value for v in values}
    assert got["SYSID_MYGCS"] == 255 and got["FS_PILOT_TIMEOUT"] == pytest.approx(0.5)
    assert got["RCMAP_YAW"] == 4 and got["RCMAP_FORWARD"] == 5 and got["SR0_EXTRA1"] == 10
    assert got["FRAME_CONFIG"] == 1 and got["FS_PILOT_INPUT"] == 2  # ArduSub's defaults
    assert got["ACRO_YAW_P"] == pytest.approx(3.375) and got["RC_OVERRIDE_TIME"] == 3
    assert any("sim-vehicle" in t.text for t in msgs["STATUSTEXT"])

    gcs.mav.param_request_read_send(1, 1, b"BATT_CAPACITY", -1)
    one = collect(gcs, 2.0, until=lambda m: m["PARAM_VALUE"])["PARAM_VALUE"][0]
    index = [p[0] for p in params].index("BATT_CAPACITY")
    assert (one.param_id, one.param_value, one.param_index) == ("BATT_CAPACITY", 18000, index)
    gcs.mav.param_request_read_send(1, 1, b"", 0)
    first = collect(gcs, 2.0, until=lambda m: m["PARAM_VALUE"])["PARAM_VALUE"][0]
    assert (first.param_id, first.param_index) == ("SYSID_THISMAV", 0)


def test_lost_manual_control_disarms_as_ardusub_does(sim, gcs):
    gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm, then send no input
    msgs = collect(gcs, 3.0, until=lambda m: any("Lost manual" in t.text for t in m["STATUSTEXT"]))
    texts = [t.text for t in msgs["STATUSTEXT"]]
    assert "Arming motors" in texts and texts.count("Lost manual control") == 1
    msgs = collect(gcs, 1.2)
    assert "Lost manual control" not in [t.text for t in msgs["STATUSTEXT"]]  # once per loss
    assert not sim.armed and sim.failsafe == "pilot input"  # FS_PILOT_INPUT 2: disarm
    assert not msgs["HEARTBEAT"][-1].base_mode & 128


def test_pilot_failsafe_warn_keeps_the_vehicle_armed(half_ooi_site, udp_port):
    with loopback_sim(half_ooi_site, udp_port, pilot_timeout_s=0.3, pilot_failsafe="warn") as sim:
        sim._set_armed(True)
        deadline = time.monotonic() + 3.0
        while not sim.pilot_lost and time.monotonic() < deadline:
            time.sleep(0.02)
        assert sim.pilot_lost and sim.armed and sim.channels == [1500] * 8


def test_gcs_failsafe_disarms_when_the_ground_station_falls_silent(half_ooi_site, udp_port):
    with loopback_sim(half_ooi_site, udp_port, gcs_timeout_s=0.5) as sim:
        veh = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{udp_port}", connect_timeout_s=3.0))
        with veh:
            veh.arm()
            veh.send_pwm(PwmCommand(surge=1600))
            veh._stop.set()  # our I/O thread dies as a killed deploy would: no heartbeat
            deadline = time.monotonic() + 3.0
            while sim.armed and time.monotonic() < deadline:
                time.sleep(0.02)
            assert not sim.armed and sim.failsafe == "GCS"


def test_scheduler_rejects_bad_rates_and_skips_zero():
    sched = TelemetryScheduler()
    sent = []
    sched.add("A", 0, lambda: sent.append("A"))
    sched.add("B", 2.0, lambda: sent.append("B"))
    for t in (0.0, 0.1, 0.5, 0.6, 1.0):
        sched.run(t)
    assert sent == ["B", "B", "B"] and sched.rates == {"B": 2.0}
    with pytest.raises(UivnavError, match="rate must be in"):
        sched.add("C", float("nan"), lambda: None)


def test_deploy_fails_safe_when_another_ground_station_overrides(sim):
    """A second GCS (same system id 255, as QGC uses) overrides yaw while deploy flies: the
    vehicle obeys both, RC_CHANNELS shows the foreign value, deploy goes neutral, says who and
    what, and disarms after its grace."""
    from pymavlink import mavutil

    events = Events()
    vehicle = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{sim.gcs_port}", connect_timeout_s=3))
    source = SimFrameSource("127.0.0.1", sim.frame_port)
    cfg = LoopConfig(rate_hz=2.5, grace_s=0.5, frame_size=(32, 24), duration_s=12.0)
    other = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{sim._conn.port.getsockname()[1]}",
        source_system=255,
        source_component=191,
    )

    stop = threading.Event()

    def push_yaw():  # the other station overrides yaw, 10 times a second
        while not stop.wait(0.1):
            other.mav.rc_channels_override_send(1, 1, *[65535] * 3, 1700, *[65535] * 4)

    class SecondGcs(Events):
        def on_tick(self, record, frame, ir):
            super().on_tick(record, frame, ir)
            if record.tick == 2:  # flying: now the other station joins
                threading.Thread(target=push_yaw, daemon=True).start()

    events = SecondGcs()
    try:
        summary = DeployLoop(source, HoldNavigator(), vehicle, cfg, [events]).run()
    finally:
        stop.set()
        other.close()
    assert summary.ticks >= 3
    what = "another ground station is overriding RC: RC channel 4 (yaw) reads 1700 µs, we send"
    assert summary.reason.startswith(f"failsafe: {what} 1"), events.text()
    assert "ignoring MAVLink" not in events.text()  # the vehicle's own packets are never foreign
    assert f"failsafe: {what}" in events.text() and "disarming" in events.text()
    assert not sim.armed
