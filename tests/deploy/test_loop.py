import logging
import os
import signal
import threading
import time
from unittest.mock import ANY

import numpy as np
import pytest
from deploy_fakes import Events, FakeNavigator, FakeSource, FakeVehicle

from uivnav.actions import Action
from uivnav.deploy.loop import DeployLoop, HoldNavigator, LoopConfig, RecorderObserver
from uivnav.deploy.recording import Recorder, decode_image, read_recording
from uivnav.errors import UivnavError

FAST = dict(rate_hz=5.0, frame_timeout_s=0.3, grace_s=0.8, poll_hz=50.0, heartbeat_timeout_s=0.5)


def run_with(source, nav, vehicle, after=None, delay=0.6, **kw):
    """Run a loop; ``after`` (a callable) fires ``delay`` s into the run from a timer thread."""
    events = Events()
    loop = DeployLoop(source, nav, vehicle, LoopConfig(**{**FAST, **kw}), [events])
    if after is not None:
        timer = threading.Timer(delay, after)
        timer.start()
    summary = loop.run()
    return loop, summary, events


def first_neutral_after(sent, t):
    return next(ts for ts, pwm in sent if ts >= t and pwm.is_neutral)


def assert_shutdown_clean(vehicle):
    assert vehicle.sent[-1][1].is_neutral
    assert not vehicle.overriding  # override released
    assert not vehicle.status().armed


def test_normal_run_commands_the_pwm_law():
    src, nav, veh = FakeSource(), FakeNavigator(Action(0, 3)), FakeVehicle()
    loop, summary, events = run_with(src, nav, veh, max_ticks=4)
    assert summary.reason == "done" and summary.ticks == 4
    commanded = [p for _, p in veh.sent if not p.is_neutral]
    assert len(commanded) == 4 and all(p.yaw == 1800 for p in commanded)
    assert veh.events[:3] == ["connect", "mode ALT_HOLD", "arm"]
    assert_shutdown_clean(veh)
    assert len(events.ticks) == 4 and events.ticks[0][0].state == "running"


def test_frozen_camera_goes_neutral_within_one_second_then_disarms():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    loop, summary, events = run_with(src, nav, veh, after=src.freeze)
    t_neutral = first_neutral_after(veh.sent, src.frozen_at)
    assert t_neutral - src.frozen_at < 1.0
    assert summary.reason.startswith("failsafe: camera frame is")
    t_disarm = next(t for t, e in veh.timed_events if e == "disarm")
    assert t_disarm - t_neutral >= 0.8 - 0.05  # grace period first
    assert "neutral PWM" in events.text()
    assert_shutdown_clean(veh)


def test_camera_that_recovers_within_grace_resumes():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()

    def blip():
        src.freeze()
        threading.Timer(0.5, src.thaw).start()

    kw = dict(after=blip, delay=0.4, grace_s=2.0, max_ticks=12)
    loop, summary, events = run_with(src, nav, veh, **kw)
    assert summary.reason == "done"
    assert "recovered from" in events.text()
    states = [r.state for r, _, _ in events.ticks]
    assert "failsafe" in states and states[-1] == "running"


def test_lost_heartbeat_goes_neutral_with_a_clear_message():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    loop, summary, events = run_with(src, nav, veh, after=veh.stop_heartbeat)
    t_neutral = first_neutral_after(veh.sent, veh.hb_stopped_at)
    assert t_neutral - veh.hb_stopped_at < 0.5 + 0.5
    assert "vehicle heartbeat lost" in events.text()
    assert summary.reason.startswith("failsafe: vehicle heartbeat lost")
    assert_shutdown_clean(veh)


def test_navigator_error_goes_neutral_at_once():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    failed_at = []

    def fail():
        failed_at.append(time.monotonic())
        nav.fail = True

    loop, summary, events = run_with(src, nav, veh, after=fail)
    t_neutral = first_neutral_after(veh.sent, failed_at[0])
    assert t_neutral - failed_at[0] <= 1.0 / FAST["rate_hz"] + 0.1  # at the next tick
    assert "navigator error: RuntimeError: boom" in events.text()
    assert summary.reason.startswith("failsafe: navigator error")
    assert_shutdown_clean(veh)


def test_ctrl_c_goes_neutral_then_disarms_after_grace():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    sent_at = []

    def ctrl_c():
        sent_at.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    loop, summary, events = run_with(src, nav, veh, after=ctrl_c)
    assert summary.reason == "interrupted"
    t_neutral = first_neutral_after(veh.sent, sent_at[0])
    t_disarm = next(t for t, e in veh.timed_events if e == "disarm")
    assert t_neutral - sent_at[0] < 0.2
    assert t_disarm - t_neutral >= 0.8 - 0.05
    assert_shutdown_clean(veh)


def test_ctrl_c_stops_the_loop_even_when_a_library_replaced_the_sigint_handler():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as rclpy or a runner might
    try:
        loop, summary, events = run_with(
            src, nav, veh, after=lambda: os.kill(os.getpid(), signal.SIGINT), grace_s=0.2
        )
        assert summary.reason == "interrupted"
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # handed back as it was
    finally:
        signal.signal(signal.SIGINT, previous)
    assert_shutdown_clean(veh)


def test_request_stop_from_another_thread():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    loop = DeployLoop(src, nav, veh, LoopConfig(**{**FAST, "grace_s": 0.1}))
    threading.Timer(0.3, loop.request_stop, args=("operator stop",)).start()
    summary = loop.run()
    assert summary.reason == "operator stop"
    assert_shutdown_clean(veh)


def test_wrong_frame_size_fails_before_arming():
    src, veh = FakeSource(32, 24), FakeVehicle()
    loop = DeployLoop(src, HoldNavigator(), veh, LoopConfig(**FAST))
    with pytest.raises(UivnavError, match="32×24 px but the navigator expects 160×120"):
        loop.run()
    assert "arm" not in veh.events and veh.sent == []
    assert src.closed and veh.events[-1] == "disconnect"


def test_resize_accepts_other_sizes():
    src, nav, veh = FakeSource(320, 180), FakeNavigator(), FakeVehicle()
    loop, summary, events = run_with(src, nav, veh, max_ticks=2, resize=True)
    assert summary.ticks == 2 and events.ticks[0][1].shape == (120, 160, 3)


def test_no_frames_at_all_fails_before_arming():
    class Silent(FakeSource):
        def read(self):
            return None

    veh = FakeVehicle()
    loop = DeployLoop(Silent(), HoldNavigator(), veh, LoopConfig(**FAST, first_frame_timeout_s=0.3))
    with pytest.raises(UivnavError, match="no frame from the fake source"):
        loop.run()
    assert "arm" not in veh.events


def test_dry_run_never_sends_nor_arms():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    loop, summary, events = run_with(src, nav, veh, max_ticks=3, dry_run=True)
    assert veh.sent == [] and "arm" not in veh.events
    assert sum(not p.is_neutral for _, p in loop.sent) == 3
    assert events.ticks[0][0].state == "dry-run"


def test_recording_holds_every_tick_ir_and_pwm(tmp_path):
    src, nav, veh = FakeSource(), FakeNavigator(Action(5, 1)), FakeVehicle()
    path = tmp_path / "run.mcap"
    with Recorder(path) as rec:
        loop = DeployLoop(src, nav, veh, LoopConfig(**FAST, max_ticks=3), [RecorderObserver(rec)])
        loop.run()
    assert not (tmp_path / "run.mcap.tmp").exists()
    msgs = read_recording(path)
    ticks = msgs["/uivnav/tick"]
    assert [t["tick"] for t in ticks] == [0, 1, 2]
    assert ticks[0]["yaw_class"] == 5 and ticks[0]["pwm"]["yaw"] == 1300
    assert ticks[0]["pwm"]["pitch"] == 1700
    assert len(msgs["/uivnav/ir"]) == 3 and len(msgs["/uivnav/camera"]) == 3
    ir = decode_image(msgs["/uivnav/ir"][2])
    assert ir.shape == (120, 160, 3) and np.all(ir == 3)  # the third call's IR
    assert any("armed" in e["message"] for e in msgs["/uivnav/event"])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"rate_hz": 0},
        {"frame_timeout_s": -1},
        {"grace_s": 100},
        {"max_ticks": 0},
        {"survey_box_m": (10.0, 0.0, -10.0, 20.0)},
        {"depth_factor": 0.5},
        {"depth_factor": float("nan")},
    ],
)
def test_bad_loop_config(kwargs):
    with pytest.raises(UivnavError):
        LoopConfig(**kwargs)


def test_failsafe_events_once_per_change_naming_every_cause(tmp_path):
    """A stale frame, then a lost heartbeat on top: two events (not one per poll), and the
    disarm names both causes; the recording holds the same few events."""
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()

    def both():
        src.freeze()
        veh.stop_heartbeat()

    path = tmp_path / "run.mcap"
    with Recorder(path) as rec:
        events = Events()
        cfg = LoopConfig(**{**FAST, "grace_s": 1.0})
        loop = DeployLoop(src, nav, veh, cfg, [events, RecorderObserver(rec)])
        threading.Timer(0.4, both).start()
        summary = loop.run()
    failsafe = [m for _, level, m in events.events if m.startswith("failsafe")]
    assert len(failsafe) == 2, failsafe
    assert failsafe[0].startswith("failsafe: camera frame is") and "heartbeat" not in failsafe[0]
    assert failsafe[1].startswith("failsafe now: camera frame is")
    assert "; vehicle heartbeat lost" in failsafe[1]
    assert "camera frame is" in summary.reason and "vehicle heartbeat lost" in summary.reason
    assert summary.failsafes == [failsafe[0][len("failsafe: ") : -len(" → neutral PWM")], ANY]
    recorded = [e["message"] for e in read_recording(path)["/uivnav/event"]]
    assert sum(m.startswith("failsafe") for m in recorded) == 2
    assert_shutdown_clean(veh)


def test_a_lost_heartbeat_is_reported_even_while_the_frame_is_stale():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()

    def both():
        veh.stop_heartbeat()
        src.freeze()

    loop, summary, events = run_with(src, nav, veh, after=both, delay=0.3, grace_s=1.5)
    assert "vehicle heartbeat lost" in summary.reason and "camera frame is" in summary.reason


def test_another_ground_station_fails_safe_saying_so():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    what = "another ground station is overriding RC: RC channel 4 (yaw) reads 1700 µs"

    def other_gcs():
        veh.foreign_rc = what

    loop, summary, events = run_with(src, nav, veh, after=other_gcs, delay=0.4)
    assert summary.reason == f"failsafe: {what}"
    assert f"failsafe: {what} → neutral PWM" in events.text()
    assert_shutdown_clean(veh)


def test_interrupt_counts_the_ticks_recorded():
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    loop, summary, events = run_with(
        src, nav, veh, after=lambda: os.kill(os.getpid(), signal.SIGINT), delay=0.7, grace_s=0.1
    )
    assert summary.reason == "interrupted"
    assert summary.ticks == len(events.ticks) >= 3
    assert f"run ended: interrupted after {summary.ticks} ticks" in events.text()


def test_observed_events_are_not_logged_twice(caplog):
    src, nav, veh = FakeSource(), FakeNavigator(), FakeVehicle()
    with caplog.at_level(logging.INFO, logger="uivnav.deploy.loop"):
        loop, summary, events = run_with(src, nav, veh, after=src.freeze)
    assert "neutral PWM" in events.text()
    assert not [r for r in caplog.records if r.levelno >= logging.INFO]
