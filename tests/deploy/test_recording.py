import math

import numpy as np
import pytest

from uivnav.deploy.pwm import PwmCommand
from uivnav.deploy.recording import Recorder, decode_image, read_recording
from uivnav.deploy.vehicle import DryRunVehicle
from uivnav.errors import UivnavError


def test_recorder_round_trip(tmp_path):
    path = tmp_path / "sub" / "r.mcap"
    rgb = np.random.default_rng(1).integers(0, 256, (12, 16, 3), dtype=np.uint8)
    with Recorder(path, record_camera=False) as rec:
        rec.tick({"tick": 0, "frame_age_s": math.inf, "attitude": (0.1, math.nan)}, rgb, rgb)
        rec.event("warning", "failsafe: test")
        assert (tmp_path / "sub" / "r.mcap.tmp").exists() and not path.exists()
    msgs = read_recording(path)
    assert "/uivnav/camera" not in msgs
    assert np.array_equal(decode_image(msgs["/uivnav/ir"][0]), rgb)  # PNG is lossless
    tick = msgs["/uivnav/tick"][0]
    assert tick["frame_age_s"] is None and tick["attitude"] == [0.1, None]
    assert msgs["/uivnav/event"] == [{"level": "warning", "message": "failsafe: test"}]


def test_recorder_errors(tmp_path):
    with pytest.raises(UivnavError, match="must end in .mcap"):
        Recorder(tmp_path / "r.bag")
    with pytest.raises(UivnavError, match="does not exist"):
        read_recording(tmp_path / "none.mcap")


def test_dry_run_vehicle_context_always_ends_safe():
    veh = DryRunVehicle()
    with pytest.raises(RuntimeError):
        with veh:
            veh.arm()
            veh.send_pwm(PwmCommand(yaw=1700))
            raise RuntimeError("crash inside")
    assert veh.sent[-1][1].is_neutral and not veh.overriding and not veh.status().armed
    assert veh.events[-3:] == ["disarm", "release", "disconnect"]
