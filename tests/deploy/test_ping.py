"""The Ping sonar reader and the simulated device on loopback, and the safety layer end to end:
sim-vehicle + deploy with the simulated sonar, a wall ahead → stop and turn before it."""

import logging
import math
import time

import numpy as np
import pytest
from deploy_fakes import Events

from uivnav.actions import HOLD
from uivnav.deploy.loop import DeployConfig, DeployLoop, LoopConfig
from uivnav.deploy.mavlink import MavlinkConfig, MavlinkVehicle
from uivnav.deploy.ping import PingConfig, PingServer, PingSonar, parse_spec
from uivnav.deploy.recording import Recorder, read_recording
from uivnav.deploy.sim_vehicle import SimVehicle, SimVehicleConfig
from uivnav.deploy.sources import SimFrameSource
from uivnav.errors import UivnavError
from uivnav.policy.shield import Shield
from uivnav.sim.camera import CameraConfig
from uivnav.sim.world import SiteMap, StartPose


@pytest.mark.parametrize(
    "spec", ["udp:127.0.0.1", "udp:127.0.0.1:0", "tcp:1.2.3.4:5", "serial:/dev/x:fast", "udp"]
)
def test_bad_specs_are_refused(spec):
    with pytest.raises(UivnavError, match="sonar"):
        parse_spec(spec, ("udp", "serial"))
    with pytest.raises(UivnavError):
        DeployConfig(source="folder:x", sonar=spec)


def test_reader_gets_ranges_no_target_and_silence(caplog):
    value = [4.25]
    server = PingServer("udpin:127.0.0.1:0", lambda: value[0]).start()
    try:
        with PingSonar(PingConfig(f"udp:127.0.0.1:{server.port}", rate_hz=20, timeout_s=0.3)) as s:
            deadline = time.monotonic() + 2.0
            while s.read() is None and time.monotonic() < deadline:
                time.sleep(0.02)
            assert s.read() == pytest.approx(4.25)
            value[0] = math.inf  # answered at confidence 0: no target
            time.sleep(0.2)
            assert s.read() == math.inf
            value[0] = None  # the device stops answering
            with caplog.at_level(logging.WARNING, logger="uivnav.deploy.ping"):
                time.sleep(0.6)
                assert s.read() is None
            assert "silent" in caplog.text and s.replies > 3
    finally:
        server.stop()


class StraightThroughShield:
    """Straight and level, through the real safety layer (sonar only: no depth)."""

    last_ir = None

    def __init__(self):
        self.shield = Shield()
        self.readings = []

    def act(self, rgb, *, attitude=None, sonar_m=None):
        self.readings.append(sonar_m)
        pitch = None if attitude is None else attitude.pitch
        return self.shield.filter(HOLD, sonar_m=sonar_m, pitch=pitch)


def test_wall_ahead_stops_and_turns_on_loopback(udp_port, tmp_path):
    classes = np.zeros((200, 300), np.uint8)
    classes[:, 100:] = 2  # a wall from x = 10 m, 6 m ahead of the start
    site = SiteMap(
        "wall", classes, 0.1, obstacle_height_m=8.0, start=StartPose(4.0, 10.0, 0.0, 2.0)
    )
    cam = CameraConfig(32, 24)
    scale = 5.0
    cfg = SimVehicleConfig(
        connection=f"udpout:127.0.0.1:{udp_port}", frame_port=0, camera=cam, camera_fps=10.0,
        time_scale=scale, sonar="udpin:127.0.0.1:0",
    )  # fmt: skip
    with SimVehicle(site, cfg) as sim:
        port = sim._sonar_server.port
        nav = StraightThroughShield()
        vehicle = MavlinkVehicle(MavlinkConfig(f"udpin:127.0.0.1:{udp_port}", connect_timeout_s=3))
        loop_cfg = LoopConfig(rate_hz=0.5 * scale, max_ticks=14, grace_s=0.2, frame_size=(32, 24))
        events = Events()
        with (
            Recorder(tmp_path / "run.mcap", record_camera=False) as rec,
            PingSonar(PingConfig(f"udp:127.0.0.1:{port}", rate_hz=20)) as sonar,
        ):
            from uivnav.deploy.loop import RecorderObserver

            observers = [events, RecorderObserver(rec)]
            summary = DeployLoop(
                SimFrameSource("127.0.0.1", sim.frame_port), nav, vehicle, loop_cfg, observers,
                sonar,
            ).run()  # fmt: skip
        assert summary.reason == "done", events.text()
        got = sim.summary()
        pose = sim.pose
    assert got["collisions"] == 0
    assert pose.x < 10.0 - 0.3  # stopped short of the wall
    assert abs(math.remainder(pose.heading, 2 * math.pi)) > math.radians(30)  # turned away
    assert any(isinstance(r, float) and r < 3.0 for r in nav.readings)
    ticks = read_recording(tmp_path / "run.mcap")["/uivnav/tick"]
    turning = [t for t in ticks if t["shield"] and t["shield"]["state"] == "turn"]
    assert turning and all(t["surge"] == 0.0 for t in turning)
    assert turning[0]["shield"]["sensors"] == "camera+sonar"
    assert turning[0]["pwm"]["surge"] == 1500 and turning[0]["pwm"]["yaw"] != 1500
    assert ticks[0]["surge"] == 1.0 and ticks[0]["pwm"]["surge"] > 1500
    assert "safety layer on: camera+sonar" in events.text()


def test_cli_refuses_bad_sonar_and_water(tmp_path, capsys):
    from uivnav.cli import main

    assert main(["deploy", "--source", f"folder:{tmp_path}", "--sonar", "tcp:1.2.3.4:5"]) == 2
    assert "error: sonar 'tcp:1.2.3.4:5'" in capsys.readouterr().err
    assert main(["sim-vehicle", "--sonar", "udp:127.0.0.1:5", "--duration", "0.1"]) == 2
    assert "error: sonar" in capsys.readouterr().err
    out = str(tmp_path / "b")
    assert main(["benchmark", "--water", "coastal_9X", "--methods", "bb", "--out", out]) == 2
    assert "unknown water type 'coastal_9X'" in capsys.readouterr().err
