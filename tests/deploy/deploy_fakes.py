"""Test helpers for deploy: free loopback ports, fake frame sources / navigators / vehicles."""

import math
import socket
import threading
import time

import numpy as np

from uivnav.actions import Action
from uivnav.deploy.sources import FrameSource
from uivnav.deploy.vehicle import DryRunVehicle, VehicleStatus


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
