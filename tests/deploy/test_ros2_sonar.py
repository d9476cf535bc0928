"""The ROS 2 node reads the forward sonar (parameter ``sonar``) and hands it to the Navigator."""

import threading

from deploy_fakes import feed_frames, ros2_marks, ros2_tester

from uivnav.actions import HOLD

pytestmark = ros2_marks()


class SonarNavigator:
    last_ir = None

    def __init__(self):
        self.readings = []

    def act(self, rgb, *, attitude=None, sonar_m=None):
        self.readings.append(sonar_m)
        return HOLD


def test_node_passes_sonar_readings_to_the_navigator():
    from uivnav.deploy.loop import LoopConfig
    from uivnav.deploy.ping import PingServer
    from uivnav.deploy.ros2_node import Ros2Config, run_ros2

    server = PingServer("udpin:127.0.0.1:0", lambda: 3.5).start()
    nav = SonarNavigator()
    loop = LoopConfig(mode=None, rate_hz=5.0, duration_s=3.0, frame_size=(32, 24), grace_s=0.2)
    cfg = Ros2Config(image_topic="/sonar_cam", loop=loop, sonar=f"udp:127.0.0.1:{server.port}")
    result = {}
    node_thread = threading.Thread(target=lambda: result.update(summary=run_ros2(cfg, nav)))
    try:
        with ros2_tester("sonar_tester") as (node, ctx):
            feed_frames(node, ctx, "/sonar_cam", node_thread)
    finally:
        server.stop()
    assert result["summary"].reason == "done"
    assert 3.5 in nav.readings and server.requests > 3
