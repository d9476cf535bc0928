"""The ROS 2 node's attitude from a sensor_msgs/Imu topic (parameter ``imu_topic``)."""

import math
import threading
import time

import pytest
from deploy_fakes import feed_frames, ros2_marks, ros2_tester

from uivnav.actions import HOLD

pytestmark = ros2_marks()


def _imu(heading_deg: float, nose_up_deg: float, covariance0: float = 0.0):
    """An Imu message of a vehicle with this heading (CCW from east) and pitch (REP 103)."""
    from sensor_msgs.msg import Imu

    cy, sy = math.cos(math.radians(heading_deg) / 2), math.sin(math.radians(heading_deg) / 2)
    down = -math.radians(nose_up_deg)  # REP 103 pitch is about y left: nose down positive
    cp, sp = math.cos(down / 2), math.sin(down / 2)
    msg = Imu()
    msg.orientation.w, msg.orientation.x = cp * cy, -sp * sy
    msg.orientation.y, msg.orientation.z = sp * cy, cp * sy
    msg.orientation_covariance[0] = covariance0
    return msg


def test_imu_orientation_reads_as_the_autopilots_attitude():
    from uivnav.deploy.loop import reported_attitude
    from uivnav.deploy.ros2_msgs import imu_attitude
    from uivnav.errors import UivnavError

    roll, pitch, yaw = imu_attitude(_imu(30.0, 10.0))
    assert roll == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(pitch) == pytest.approx(10.0)  # nose up, as ATTITUDE reports it
    assert math.degrees(yaw) == pytest.approx(60.0)  # clockwise from north
    att = reported_attitude((roll, pitch, yaw))
    assert math.degrees(att.heading) == pytest.approx(30.0)
    assert math.degrees(att.pitch) == pytest.approx(10.0)
    with pytest.raises(UivnavError, match="no orientation"):
        imu_attitude(_imu(0.0, 0.0, covariance0=-1.0))
    zero = _imu(0.0, 0.0)
    zero.orientation.w = 0.0
    with pytest.raises(UivnavError, match="not a rotation"):
        imu_attitude(zero)
    zero.orientation.x = math.nan
    with pytest.raises(UivnavError, match="not a rotation"):
        imu_attitude(zero)


def test_vehicle_reports_fresh_imu_attitude_and_counts_bad_messages():
    from uivnav.deploy.pwm import PwmConfig
    from uivnav.deploy.ros2_node import RosTopicVehicle

    with ros2_tester("imu_vehicle") as (node, _):
        vehicle = RosTopicVehicle(node, PwmConfig(), "/imu_unit", imu_max_age_s=0.3)
        assert vehicle.status().attitude is None  # nothing heard yet
        vehicle._on_imu(_imu(0.0, 0.0, covariance0=-1.0))
        assert vehicle.bad_imu == 1 and vehicle.status().attitude is None
        vehicle._on_imu(_imu(90.0, -5.0))
        _, pitch, yaw = vehicle.status().attitude
        assert math.degrees(pitch) == pytest.approx(-5.0) and yaw == pytest.approx(0.0, abs=1e-9)
        time.sleep(0.4)
        assert vehicle.status().attitude is None  # stale: none


def test_node_hands_the_imu_attitude_to_the_navigator():
    from sensor_msgs.msg import Imu

    from uivnav.deploy.loop import LoopConfig
    from uivnav.deploy.ros2_node import Ros2Config, run_ros2

    attitudes = []

    class Recorder:
        last_ir = None

        def act(self, rgb, *, attitude=None):
            attitudes.append(attitude)
            return HOLD

    loop = LoopConfig(mode=None, rate_hz=5.0, duration_s=3.0, frame_size=(32, 24), grace_s=0.2)
    cfg = Ros2Config(image_topic="/imu_cam", loop=loop, imu_topic="/imu_test")
    result = {}
    node_thread = threading.Thread(target=lambda: result.update(summary=run_ros2(cfg, Recorder())))
    with ros2_tester("imu_tester") as (node, ctx):
        pub = node.create_publisher(Imu, "/imu_test", 10)
        node.create_timer(0.05, lambda: pub.publish(_imu(45.0, 20.0)))
        feed_frames(node, ctx, "/imu_cam", node_thread)
    assert result["summary"].reason == "done"
    heard = [a for a in attitudes if a is not None]
    assert heard, "the navigator never got an attitude"
    assert math.degrees(heard[-1].heading) == pytest.approx(45.0)
    assert math.degrees(heard[-1].pitch) == pytest.approx(20.0)


def test_bad_imu_options_are_refused():
    from uivnav.deploy.ros2_node import Ros2Config
    from uivnav.errors import UivnavError

    with pytest.raises(UivnavError, match="IMU topic"):
        Ros2Config(imu_topic="3bad")
    for age in (0.0, math.nan, 100.0):
        with pytest.raises(UivnavError, match="imu_max_age_s"):
            Ros2Config(imu_max_age_s=age)
