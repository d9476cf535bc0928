"""The MAVLink emulator, its camera server, and the deploy loop end to end on loopback."""

import http.client
import json
import math
import time

import numpy as np
import pytest
from deploy_fakes import CAM, Events, loopback_sim

from uivnav.actions import HOLD, Action
from uivnav.deploy.loop import DeployLoop, LoopConfig
from uivnav.deploy.mavlink import MavlinkConfig, MavlinkVehicle
from uivnav.deploy.sim_vehicle import SimVehicle, SimVehicleConfig, ned_yaw
from uivnav.deploy.sources import SimFrameSource
from uivnav.errors import UivnavError
from uivnav.sim.metrics import MetricsAccumulator
from uivnav.sim.vehicle import VehicleConfig, start_pose, step

SCALE = 5.0  # sim seconds per wall second: one 2 s control period every 0.4 s


class TurnThenStraight:
    """Trivial navigator: three 15° left turns, then straight and level."""

    last_ir = None

    def __init__(self):
        self.actions = []

    def act(self, rgb, *, attitude=None):
        assert rgb.shape == (24, 32, 3)
        action = Action(6, 3) if len(self.actions) < 3 else HOLD
        self.actions.append(action)
        return action


@pytest.fixture
def sim(half_ooi_site, udp_port):
    with loopback_sim(half_ooi_site, udp_port, camera_fps=10.0, time_scale=SCALE) as s:
        yield s


def get(port, path):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=2.0)
    conn.request("GET", path)
    resp = conn.getresponse()
    body = resp.read()
    conn.close()
    return resp, body


def test_camera_server(sim):
    resp, body = get(sim.frame_port, "/info")
    assert json.loads(body)["width"] == 32
    resp, body = get(sim.frame_port, "/frame?after=-1")
    assert resp.status == 200 and body[:4] == b"\x89PNG"
    seq = int(resp.getheader("X-Frame-Seq"))
    resp, _ = get(sim.frame_port, f"/frame?after={seq + 1000}")
    assert resp.status == 204
    assert get(sim.frame_port, "/nope")[0].status == 404
    assert get(sim.frame_port, "/frame?after=x")[0].status == 400
    src = SimFrameSource("127.0.0.1", sim.frame_port)
    with src:
        deadline = time.monotonic() + 2.0
        while src.read() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        t, rgb = src.read()
        assert rgb.shape == (24, 32, 3) and rgb.dtype == np.uint8


def test_ned_yaw_convention():
    assert ned_yaw(0.0) == pytest.approx(math.pi / 2)  # east
    assert ned_yaw(math.pi / 2) == pytest.approx(0.0)  # north


def test_an_override_lapses_after_rc_override_time(half_ooi_site, udp_port):
    cfg = SimVehicleConfig(
        connection=f"udpout:127.0.0.1:{udp_port}", frame_port=0, camera=CAM, override_time_s=0.3
    )
    sim = SimVehicle(half_ooi_site, cfg)
    sim.channels[4] = 1600
    sim._last_override = time.monotonic()
    assert sim._inputs(time.monotonic())[2] == pytest.approx(1.0)
    assert sim._inputs(time.monotonic() + 0.5)[2] == 0.0
    assert sim.channels == [1500] * 8


def test_end_to_end_survey_on_loopback(sim, half_ooi_site, tmp_path):
    """sim-vehicle + deploy loop over MAVLink and the HTTP camera for eight control periods.

    The emulator's metrics are compared with a kinematic replay of the same commands through
    the benchmark's ``step``: the emulator turns continuously during a period instead of at its
    start (measured here: OOI fraction 0.29 vs 0.35, path 8.0 m vs 8.0 m) and the two
    processes are not in lockstep, so we allow 10 % on the path length and 0.1 on the fraction.
    """
    nav = TurnThenStraight()
    events = Events()
    vehicle = MavlinkVehicle(
        MavlinkConfig(f"udpin:127.0.0.1:{sim.gcs_port}", connect_timeout_s=3.0)
    )
    source = SimFrameSource("127.0.0.1", sim.frame_port)
    cfg = LoopConfig(rate_hz=0.5 * SCALE, max_ticks=8, grace_s=0.2, frame_size=(32, 24))
    summary = DeployLoop(source, nav, vehicle, cfg, [events]).run()
    assert summary.reason == "done", events.text()
    assert summary.failsafes == []
    time.sleep(0.3)
    assert not sim.armed and sim.channels[:6] == [1500] * 6  # disarmed, override released

    got = sim.summary()
    assert set(got) >= {"path_length_m", "ooi_distance_m", "ooi_fraction", "collisions"}
    assert got["collisions"] == 0 and got["out_of_site"] == 0
    assert 0.0 < got["ooi_fraction"] < 1.0
    assert math.degrees(sim.pose.heading) == pytest.approx(45.0, abs=6.0)

    replay = MetricsAccumulator(half_ooi_site, CAM)
    pose = start_pose(half_ooi_site)
    for action in nav.actions:
        res = step(half_ooi_site, pose, action, VehicleConfig())
        replay.add(res)
        pose = res.pose
    want = replay.summary()
    assert got["path_length_m"] == pytest.approx(want["path_length_m"], rel=0.1)
    assert got["ooi_fraction"] == pytest.approx(want["ooi_fraction"], abs=0.1)

    doc = json.loads(sim.save(tmp_path / "traj.json").read_text())
    assert doc["metrics"]["steps"] >= 7 and len(doc["trajectory"]) > 10
    assert {"t", "x", "y", "heading", "armed"} <= set(doc["trajectory"][-1])


def test_lost_mavlink_link_fails_safe(sim):
    """The emulator stops talking at the second tick: the loop goes neutral with a message."""

    class CutAtTick(Events):
        def on_tick(self, record, frame, ir):
            super().on_tick(record, frame, ir)
            if record.tick == 1:
                sim.cut_link()

    events = CutAtTick()
    vehicle = MavlinkVehicle(
        MavlinkConfig(
            f"udpin:127.0.0.1:{sim.gcs_port}", connect_timeout_s=3.0, command_timeout_s=0.5
        )
    )
    source = SimFrameSource("127.0.0.1", sim.frame_port)
    cfg = LoopConfig(rate_hz=0.5 * SCALE, heartbeat_timeout_s=1.2, grace_s=0.3, frame_size=(32, 24))
    loop = DeployLoop(source, TurnThenStraight(), vehicle, cfg, [events])
    summary = loop.run()
    assert summary.reason.startswith("failsafe: vehicle heartbeat lost"), events.text()
    assert "neutral PWM" in events.text()
    t_seen = next(t for t, _, m in events.events if "heartbeat lost" in m)
    t_neutral = next(t for t, p in loop.sent if p.is_neutral and t >= t_seen - 0.05)
    assert t_neutral - t_seen < 0.1


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        (
            "origin_lat_deg",
            1000.0,
            r"origin_lat_deg must be a number in \[-90, 90\] degrees, got 1000",
        ),
        ("origin_lat_deg", math.nan, r"origin_lat_deg .* got nan"),
        ("origin_lon_deg", -180.5, r"origin_lon_deg must be a number in \[-180, 180\] degrees"),
        ("origin_lon_deg", True, r"origin_lon_deg .* got True"),
        ("seed", -1, r"seed must be an integer in 0\.\.2\*\*128-1, got -1"),
    ],
)
def test_bad_origin_or_seed_is_refused_before_it_starts(field, value, message):
    with pytest.raises(UivnavError, match=message):
        SimVehicleConfig(**{field: value})
    SimVehicleConfig(origin_lat_deg=-90, origin_lon_deg=180.0, seed=2**128 - 1)  # the bounds
