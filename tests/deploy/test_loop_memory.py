"""The deploy loop flies the survey memory: ATTITUDE into it, its state into the recording,
an empty memory each run and after a failsafe."""

import math
import threading

import numpy as np
from deploy_fakes import Events, FakeSource, FakeVehicle

from uivnav.actions import Action
from uivnav.deploy.loop import DeployLoop, LoopConfig, reported_attitude
from uivnav.deploy.vehicle import VehicleStatus
from uivnav.perception.memory import MemoryConfig, SurveyMemory

FAST = dict(rate_hz=5.0, frame_timeout_s=0.3, grace_s=2.0, poll_hz=50.0, heartbeat_timeout_s=0.5)


class MemoryNavigator:
    """Feeds a flat, all-OOI depth frame to a real survey memory each tick; counts resets."""

    def __init__(self) -> None:
        self.memory = SurveyMemory()
        self.last_ir = None
        self.attitudes = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1
        self.memory.reset()

    def act(self, rgb, *, attitude=None):
        self.attitudes.append(attitude)
        depth = np.full((30, 40), 6.0, np.float32)
        self.memory.observe(depth, np.ones((30, 40), np.uint8), attitude)
        self.memory.command(Action(3, 3))
        return Action(3, 3)


class HeadingVehicle(FakeVehicle):
    """Reports ArduSub's ATTITUDE: yaw 90° (east, clockwise from north), pitch 0."""

    def status(self):
        st = super().status()
        east = (0.0, 0.0, math.pi / 2)
        return VehicleStatus(
            st.connected, st.heartbeat_age_s, st.armed, st.mode, attitude=east,
            foreign_rc=st.foreign_rc,
        )  # fmt: skip


def test_attitude_is_converted_from_ned_to_the_world_frame():
    att = reported_attitude((0.1, 0.2, 0.0))  # yaw 0: north
    assert att.heading == math.pi / 2 and att.pitch == 0.2
    assert reported_attitude((0.0, 0.0, math.pi / 2)).heading == 0.0  # yaw 90° cw: east
    assert reported_attitude(None) is None


def test_the_loop_feeds_attitude_records_the_memory_and_starts_empty():
    nav, events = MemoryNavigator(), Events()
    nav.memory.observe(np.full((30, 40), 6.0, np.float32), np.ones((30, 40), np.uint8))
    loop = DeployLoop(FakeSource(), nav, HeadingVehicle(), LoopConfig(**FAST, max_ticks=4),
                      [events])  # fmt: skip
    assert loop.run().ticks == 4
    assert nav.resets == 1 and nav.memory.attitude_missing == 0  # emptied at the start
    assert all(a.heading == 0.0 for a in nav.attitudes)
    memory = [r.memory for r, _, _ in events.ticks]
    assert [m["x_m"] for m in memory] == [0.0, 1.0, 2.0, 3.0]  # east, one nominal run a tick
    assert memory[-1]["imaged_cells"] > 0 and memory[-1]["heading_rad"] == 0.0
    assert not any(m["survey_box_in_use"] for m in memory)  # none was given


def test_the_recording_says_whether_the_survey_box_is_in_use():
    nav, events = MemoryNavigator(), Events()
    nav.memory = SurveyMemory(MemoryConfig(survey_box_m=(-5.0, -5.0, 30.0, 20.0)))
    loop = DeployLoop(FakeSource(), nav, HeadingVehicle(), LoopConfig(**FAST, max_ticks=3),
                      [events])  # fmt: skip
    assert loop.run().ticks == 3
    assert all(r.memory["survey_box_in_use"] for r, _, _ in events.ticks)


def test_no_attitude_flies_on_the_commanded_heading_and_a_failsafe_resets_the_memory():
    src, nav, events = FakeSource(), MemoryNavigator(), Events()

    def blip():
        src.freeze()
        threading.Timer(0.5, src.thaw).start()

    loop = DeployLoop(src, nav, FakeVehicle(), LoopConfig(**FAST, max_ticks=10), [events])
    threading.Timer(0.5, blip).start()
    summary = loop.run()
    assert summary.reason == "done"
    assert nav.memory.attitude_missing > 0  # FakeVehicle reports no ATTITUDE
    assert nav.resets == 2 and "survey memory reset after the failsafe" in events.text()
    running = [r.memory["x_m"] for r, _, _ in events.ticks if r.state == "running"]
    assert running[-1] < len(running) - 1  # the dead reckoning started again after the reset
