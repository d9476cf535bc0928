"""Test helpers for deploy: free loopback ports, fake frame sources / navigators / vehicles, a
sim-vehicle on loopback and a ROS 2 test node."""

import contextlib
import math
import socket
import threading
import time

import numpy as np
import pytest

from uivnav.actions import Action
from uivnav.deploy.sim_vehicle import SimVehicle, SimVehicleConfig
from uivnav.deploy.sources import FrameSource
from uivnav.deploy.vehicle import DryRunVehicle, VehicleStatus
from uivnav.sim.camera import CameraConfig

CAM = CameraConfig(width=32, height=24)  # the emulator's camera in these tests


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeSource(FrameSource):
    """Live frames of a given size until ``freeze()``; then the last frame stays (stale)."""

    name = "fake"

    def __init__(self, width=160, height=120):
        self.size = (width, height)
        self.frozen_at = None
        self._last = None
        self.closed = False

    def open(self):
        self.closed = False

    def close(self):
        self.closed = True

    def freeze(self):
        self.frozen_at = time.monotonic()

    def thaw(self):
        self.frozen_at = None

    def read(self):
        if self.frozen_at is None or self._last is None:
            w, h = self.size
            self._last = (time.monotonic(), np.full((h, w, 3), 80, np.uint8))
        return self._last


RIGHT = Action(0, 3)


class FakeNavigator:
    """Returns ``action``; raises while ``fail`` is set; exposes an IR like the Navigator."""

    def __init__(self, action=RIGHT):
        self.action = action
        self.fail = False
        self.calls = 0
        self.last_ir = None

    def act(self, rgb, *, attitude=None):
        self.calls += 1
        if self.fail:
            raise RuntimeError("boom")
        self.last_ir = np.full(rgb.shape, self.calls % 256, np.uint8)
        return self.action


class FakeVehicle(DryRunVehicle):
    """A dry-run vehicle whose heartbeat can be stopped, with timestamps of its events."""

    def __post_init__(self):
        super().__post_init__()
        self.hb_stopped_at = None
        self.foreign_rc = ""
        self.timed_events = []
        self._lock = threading.Lock()

    def _event(self, text):
        super()._event(text)
        self.timed_events.append((time.monotonic(), text))

    def stop_heartbeat(self):
        self.hb_stopped_at = time.monotonic()

    def status(self):
        st = super().status()
        age = 0.0 if self.hb_stopped_at is None else time.monotonic() - self.hb_stopped_at
        return VehicleStatus(
            connected=st.connected,
            heartbeat_age_s=age if st.connected else math.inf,
            armed=st.armed,
            mode=st.mode,
            foreign_rc=self.foreign_rc,
        )


class Events:
    """Observer that keeps every event and tick record."""

    def __init__(self):
        self.events = []
        self.ticks = []

    def on_tick(self, record, frame, ir):
        self.ticks.append((record, frame, ir))

    def on_event(self, level, message):
        self.events.append((time.monotonic(), level, message))

    def text(self):
        return "\n".join(m for _, _, m in self.events)


def ground_station(port: int):
    """A plain pymavlink ground station (system 255) on the port the emulator sends to,
    aimed at the vehicle once its heartbeat came."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
    )
    assert conn.wait_heartbeat(timeout=3.0) is not None
    conn.target_system, conn.target_component = 1, 1
    return conn


@contextlib.contextmanager
def loopback_sim(site, gcs_port: int, **options):
    """A running sim-vehicle with camera ``CAM`` served on a free port, sending MAVLink to
    ``gcs_port`` on loopback (kept as ``sim.gcs_port``); ``options`` are further config fields."""
    cfg = SimVehicleConfig(
        connection=f"udpout:127.0.0.1:{gcs_port}", frame_port=0, camera=CAM, **options
    )
    with SimVehicle(site, cfg) as sim:
        sim.gcs_port = gcs_port
        yield sim


def ros2_marks() -> list:
    """``pytestmark`` of a ROS 2 test module: marked ``ros2``, skipped without the ros2 extra, and
    on loopback in a private domain (conftest's ``loopback_ros``)."""
    from uivnav.deploy.ros2_msgs import ros2_import_error

    reason = ros2_import_error()
    return [
        pytest.mark.ros2,
        pytest.mark.skipif(reason is not None, reason=str(reason)),
        pytest.mark.usefixtures("loopback_ros"),
    ]


@contextlib.contextmanager
def ros2_tester(name: str):
    """Yield ``(node, ctx)``: a test node ``name`` in a private rclpy context, shut down after."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield rclpy.create_node(name, context=ctx), ctx
    finally:
        ctx.try_shutdown()


def feed_frames(node, ctx, topic: str, node_thread, timeout_s: float = 10.0):
    """Publish a grey 32×24 frame on ``topic`` from the test node while ``node_thread`` (the
    node under test) runs, then join it; returns the executor for any last spins."""
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from uivnav.deploy.ros2_msgs import rgb_to_image

    pub = node.create_publisher(Image, topic, 1)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    node_thread.start()
    frame = rgb_to_image(np.full((24, 32, 3), 90, np.uint8))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and node_thread.is_alive():
        pub.publish(frame)
        ex.spin_once(timeout_sec=0.05)
    node_thread.join(timeout=5.0)
    return ex
