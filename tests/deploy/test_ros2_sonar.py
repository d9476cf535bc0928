"""The ROS 2 node reads the forward sonar (parameter ``sonar``) and hands it to the Navigator."""

import os
import threading

import pytest
from deploy_fakes import feed_frames

from uivnav.actions import HOLD
from uivnav.deploy.ros2_msgs import ros2_import_error

REASON = ros2_import_error()
pytestmark = [pytest.mark.ros2, pytest.mark.skipif(REASON is not None, reason=str(REASON))]


@pytest.fixture(autouse=True)
def loopback_ros(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))


class SonarNavigator:
    last_ir = None

    def __init__(self):
        self.readings = []

    def act(self, rgb, *, attitude=None, sonar_m=None):
        self.readings.append(sonar_m)
        return HOLD


def test_node_passes_sonar_readings_to_the_navigator():
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from uivnav.deploy.loop import LoopConfig
    from uivnav.deploy.ping import PingServer
    from uivnav.deploy.ros2_node import Ros2Config, run_ros2

    server = PingServer("udpin:127.0.0.1:0", lambda: 3.5).start()
    nav = SonarNavigator()
    loop = LoopConfig(mode=None, rate_hz=5.0, duration_s=3.0, frame_size=(32, 24), grace_s=0.2)
    cfg = Ros2Config(image_topic="/sonar_cam", loop=loop, sonar=f"udp:127.0.0.1:{server.port}")
    result = {}
    node_thread = threading.Thread(target=lambda: result.update(summary=run_ros2(cfg, nav)))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("sonar_tester", context=ctx)
        feed_frames(node, ctx, "/sonar_cam", node_thread)
    finally:
        ctx.try_shutdown()
        server.stop()
    assert result["summary"].reason == "done"
    assert 3.5 in nav.readings and server.requests > 3
