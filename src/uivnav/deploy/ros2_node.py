"""ROS 2 shell over the deploy loop (optional extra ``ros2``: rclpy, sensor_msgs, geometry_msgs).

``uivnav ros2`` runs node ``uivnav``: it subscribes to a ``sensor_msgs/Image`` topic
(``rgb8``, ``bgr8`` or ``mono8``) and, at ``rate_hz``, runs the same :class:`DeployLoop` as the
MAVLink path with a :class:`RosTopicVehicle` that publishes instead of driving an autopilot:

- ``/uivnav/cmd_vel`` (geometry_msgs/Twist): the PWM law's velocities ν = c·α per DOF, read
  back from the clamped PWM, with REP-103 body-frame signs: ``linear.x`` surge, ``linear.z``
  heave (up), ``angular.z`` yaw (counter-clockwise positive, i.e. minus our clockwise steps),
  ``angular.y`` pitch (nose-down positive in REP 103, i.e. minus our upward steps). All zero on
  a failsafe.
- ``/uivnav/action`` (std_msgs/UInt8MultiArray): ``[yaw_class, pitch_class]`` each tick the
  Navigator acted;
- ``/uivnav/ir`` (sensor_msgs/Image, rgb8): the Navigator's IR, when it has one;
- ``/uivnav/status`` (std_msgs/String): JSON of every tick record and event.

Parameters (``--ros-args -p name:=value``): ``image_topic``, ``rate_hz``, ``frame_timeout_s``,
``grace_s``, ``alpha``, ``gain_pitch``, ``gain_yaw``, ``gain_surge``, ``gain_heave``,
``surge_command``, ``heave_command``, ``resize``, ``sonar`` (``udp:HOST:PORT`` or
``serial:DEVICE[:BAUD]``: a forward Ping sonar for the safety layer; empty: camera only),
``imu_topic`` (a sensor_msgs/Imu topic with the vehicle's orientation, e.g. MAVROS's
``/mavros/imu/data``: the attitude the survey memory dead-reckons with and the safety layer
reads the pitch from, as ``ATTITUDE`` on the MAVLink path; empty: none, the memory then runs on
the commanded heading, with a warning). An orientation older than ``imu_max_age_s`` counts as
none; messages without a usable orientation are ignored and counted.

rclpy's own signal handlers are not installed, so Ctrl-C reaches the loop's failsafe.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import threading
import time
from dataclasses import dataclass, field, replace

from uivnav.deploy.loop import DeployLoop, LoopConfig, RunSummary, TickRecord
from uivnav.deploy.pwm import DOFS, PwmCommand, PwmConfig, pwm_to_command
from uivnav.deploy.ros2_msgs import OwnNode, check_topic, imu_attitude, require_ros2, rgb_to_image
from uivnav.deploy.sources import RosImageSource
from uivnav.deploy.vehicle import VehicleInterface, VehicleStatus
from uivnav.errors import UivnavError

log = logging.getLogger(__name__)


class RosTopicVehicle(VehicleInterface):
    """A 'vehicle' that publishes ``cmd_vel`` (ν per DOF) instead of driving an autopilot, and
    reports the attitude of an ``imu_topic`` (sensor_msgs/Imu) when given one."""

    name = "ros2"

    def __init__(
        self,
        node,
        pwm_config: PwmConfig,
        imu_topic: str | None = None,
        imu_max_age_s: float = 1.0,
    ) -> None:
        from geometry_msgs.msg import Twist

        self.node = node
        self.pwm_config = pwm_config
        self._pub = node.create_publisher(Twist, "~/cmd_vel", 10)
        self._armed = False
        self.mode = "ros2"
        self.imu_max_age_s = imu_max_age_s
        self.bad_imu = 0
        self._lock = threading.Lock()
        self._attitude: tuple[float, float, float] | None = None
        self._attitude_at = -math.inf
        if imu_topic:
            from sensor_msgs.msg import Imu

            node.create_subscription(Imu, check_topic(imu_topic, "IMU"), self._on_imu, 10)

    def _on_imu(self, msg) -> None:
        try:
            attitude = imu_attitude(msg)
        except UivnavError as exc:
            self.bad_imu += 1
            if self.bad_imu % 100 == 1:
                log.warning("ros2: IMU message ignored (%d so far): %s", self.bad_imu, exc)
            return
        with self._lock:
            self._attitude, self._attitude_at = attitude, time.monotonic()

    def connect(self) -> None:
        return

    def disconnect(self) -> None:
        return

    def arm(self) -> None:
        self._armed = True

    def disarm(self) -> None:
        self._armed = False

    def set_mode(self, mode: str) -> None:
        self.mode = mode

    def twist(self, pwm: PwmCommand):
        from geometry_msgs.msg import Twist

        nu = {d: pwm_to_command(v, d, self.pwm_config) * self.pwm_config.alpha
              for d, v in pwm.as_dict().items()}  # fmt: skip
        msg = Twist()
        msg.linear.x = float(nu["surge"])
        msg.linear.z = float(nu["heave"])
        msg.angular.z = -float(nu["yaw"])
        msg.angular.y = -float(nu["pitch"])
        return msg

    def send_pwm(self, pwm: PwmCommand) -> None:
        self._pub.publish(self.twist(pwm))

    def release(self) -> None:
        self.send_pwm(PwmCommand.neutral())

    def status(self) -> VehicleStatus:
        with self._lock:
            fresh = time.monotonic() - self._attitude_at <= self.imu_max_age_s
            attitude = self._attitude if fresh else None
        return VehicleStatus(
            connected=True,
            heartbeat_age_s=0.0,
            armed=self._armed,
            mode=self.mode,
            attitude=attitude,
        )


class RosPublisher:
    """Loop observer publishing ``~/action``, ``~/ir`` and ``~/status``."""

    def __init__(self, node) -> None:
        from sensor_msgs.msg import Image
        from std_msgs.msg import String, UInt8MultiArray

        self.node = node
        self._action = node.create_publisher(UInt8MultiArray, "~/action", 10)
        self._ir = node.create_publisher(Image, "~/ir", 2)
        self._status = node.create_publisher(String, "~/status", 10)

    def on_tick(self, record: TickRecord, frame, ir) -> None:
        from std_msgs.msg import String, UInt8MultiArray

        if record.yaw_class is not None:
            self._action.publish(UInt8MultiArray(data=[record.yaw_class, record.pitch_class]))
        if ir is not None:
            self._ir.publish(rgb_to_image(ir, self.node.get_clock().now().to_msg(), "ir"))
        doc = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
               for k, v in record.to_dict().items()}  # fmt: skip
        self._status.publish(String(data=json.dumps(doc)))

    def on_event(self, level: str, message: str) -> None:
        from std_msgs.msg import String

        self._status.publish(String(data=json.dumps({"level": level, "message": message})))


@dataclass(frozen=True)
class Ros2Config:
    """What ``uivnav ros2`` needs; ROS parameters of the same names override it at start."""

    image_topic: str = "/camera/image_raw"  # sensor_msgs/Image topic of the camera
    loop: LoopConfig = field(default_factory=lambda: LoopConfig(mode=None))
    ros_args: tuple[str, ...] = ()
    sonar: str | None = None  # the forward Ping sonar for the safety layer (uivnav.deploy.ping)
    imu_topic: str | None = None  # sensor_msgs/Imu topic of the vehicle's orientation
    imu_max_age_s: float = 1.0  # an orientation older than this counts as none

    def __post_init__(self) -> None:
        if self.imu_topic:
            check_topic(self.imu_topic, "IMU")
        age = self.imu_max_age_s
        if isinstance(age, bool) or not isinstance(age, (int, float)) or not 0 < age <= 60:
            raise UivnavError(f"imu_max_age_s must be a number in (0, 60] s, got {age!r}")


_PARAMS = ("rate_hz", "frame_timeout_s", "grace_s", "resize")


def _apply_parameters(node, cfg: Ros2Config) -> tuple[str, LoopConfig]:
    """Declare the node's parameters (defaults from ``cfg``) and read them back."""
    loop, pwm = cfg.loop, cfg.loop.pwm
    topic = node.declare_parameter("image_topic", cfg.image_topic).value
    loop_vals = {n: node.declare_parameter(n, getattr(loop, n)).value for n in _PARAMS}
    pwm_names = ("alpha", "surge_command", "heave_command") + tuple(f"gain_{d}" for d in DOFS)
    pwm_vals = {
        n: float(node.declare_parameter(n, float(getattr(pwm, n))).value) for n in pwm_names
    }
    return topic, replace(loop, pwm=replace(pwm, **pwm_vals), **loop_vals)


def run_ros2(cfg: Ros2Config, navigator) -> RunSummary:
    """Run node ``uivnav`` until the loop ends (duration, Ctrl-C, or a failsafe stop)."""
    require_ros2()
    own = OwnNode("uivnav", list(cfg.ros_args) or None)
    try:
        topic, loop_cfg = _apply_parameters(own.node, cfg)
        source = RosImageSource(topic, node=own.node)
        imu = own.node.declare_parameter("imu_topic", cfg.imu_topic or "").value or None
        age = float(own.node.declare_parameter("imu_max_age_s", float(cfg.imu_max_age_s)).value)
        checked = replace(cfg, imu_topic=imu, imu_max_age_s=age)  # the same checks as the options
        vehicle = RosTopicVehicle(own.node, loop_cfg.pwm, checked.imu_topic, checked.imu_max_age_s)
        spec = own.node.declare_parameter("sonar", cfg.sonar or "").value or None
        with contextlib.ExitStack() as stack:
            sonar = None
            if spec:
                from uivnav.deploy.ping import PingConfig, PingSonar

                sonar = stack.enter_context(PingSonar(PingConfig(spec)))
            observers = [RosPublisher(own.node)]
            return DeployLoop(source, navigator, vehicle, loop_cfg, observers, sonar).run()
    finally:
        own.close()
