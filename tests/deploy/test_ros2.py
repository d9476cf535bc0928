"""The ROS 2 node on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a private domain)."""

import json
import threading

import numpy as np
import pytest
from deploy_fakes import FakeNavigator, feed_frames, ros2_marks, ros2_tester

from uivnav.actions import Action

pytestmark = ros2_marks()


def test_image_conversions():
    from sensor_msgs.msg import Image

    from uivnav.deploy.ros2_msgs import image_to_rgb, rgb_to_image
    from uivnav.errors import UivnavError

    rgb = np.random.default_rng(0).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    assert np.array_equal(image_to_rgb(rgb_to_image(rgb)), rgb)
    bgr = rgb_to_image(rgb[:, :, ::-1])
    bgr.encoding = "bgr8"
    assert np.array_equal(image_to_rgb(bgr), rgb)
    mono = Image(height=2, width=3, encoding="mono8", step=4, data=bytes(range(8)))
    out = image_to_rgb(mono)
    assert out.shape == (2, 3, 3) and out[1, 0, 2] == 4  # row padding skipped
    with pytest.raises(UivnavError, match="'yuv422'"):
        image_to_rgb(Image(height=1, width=1, encoding="yuv422", step=2, data=b"ab"))


def test_node_takes_frames_and_publishes_actions_ir_status():
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import Image
    from std_msgs.msg import String, UInt8MultiArray

    from uivnav.deploy.loop import LoopConfig
    from uivnav.deploy.ros2_node import Ros2Config, run_ros2

    nav = FakeNavigator(Action(0, 5))
    loop = LoopConfig(mode=None, rate_hz=5.0, duration_s=4.0, frame_size=(32, 24), grace_s=0.2)
    cfg = Ros2Config(image_topic="/test_cam", loop=loop)
    result = {}
    node_thread = threading.Thread(target=lambda: result.update(summary=run_ros2(cfg, nav)))
    with ros2_tester("tester") as (node, ctx):
        got = {"action": [], "cmd_vel": [], "ir": [], "status": []}
        node.create_subscription(UInt8MultiArray, "/uivnav/action", got["action"].append, 10)
        node.create_subscription(Twist, "/uivnav/cmd_vel", got["cmd_vel"].append, 10)
        node.create_subscription(Image, "/uivnav/ir", got["ir"].append, 10)
        node.create_subscription(String, "/uivnav/status", got["status"].append, 10)
        ex = feed_frames(node, ctx, "/test_cam", node_thread)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.02)
    assert result["summary"].reason == "done"
    assert len(got["action"]) >= 3
    assert list(got["action"][0].data) == [0, 5]
    twist = next(t for t in got["cmd_vel"] if t.angular.z != 0)
    assert twist.angular.z == pytest.approx(-3.0)  # 3 steps clockwise = negative CCW rate
    assert twist.angular.y == pytest.approx(2.0)  # 2 steps down = positive REP-103 pitch
    assert twist.linear.x == pytest.approx(1.0)
    assert got["cmd_vel"][-1].angular.z == 0.0  # neutral at the end
    assert got["ir"] and got["ir"][0].encoding == "rgb8" and got["ir"][0].width == 32
    states = [json.loads(s.data) for s in got["status"]]
    assert any(s.get("state") == "running" for s in states)


def test_image_source_is_pinned_to_the_first_publisher():
    import time

    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from uivnav.deploy.ros2_msgs import rgb_to_image
    from uivnav.deploy.sources import RosImageSource

    with ros2_tester("camera_test") as (node, ctx):
        source = RosImageSource("/pinned/image", node=node)
        source.open()
        camera = node.create_publisher(Image, "/pinned/image", 1)
        stranger = node.create_publisher(Image, "/pinned/image", 1)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ours = rgb_to_image(np.full((2, 3, 3), 10, np.uint8))
        theirs = rgb_to_image(np.full((2, 3, 3), 200, np.uint8))
        deadline = time.monotonic() + 10.0
        while source.read() is None and time.monotonic() < deadline:
            camera.publish(ours)
            ex.spin_once(timeout_sec=0.05)
        assert source.read() is not None and source.warnings == ()
        while source.foreign_frames < 3 and time.monotonic() < deadline:
            stranger.publish(theirs)
            ex.spin_once(timeout_sec=0.05)
        assert source.foreign_frames >= 3
        assert int(source.read()[1][0, 0, 0]) == 10  # the stranger's frames never showed
        assert source.warnings and "pinned to its first publisher" in source.warnings[0]
        source.close()
