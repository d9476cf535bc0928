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
``surge_command``, ``heave_command``, ``resize``.

rclpy's own signal handlers are not installed, so Ctrl-C reaches the loop's failsafe.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from uivnav.deploy.loop import DeployLoop, LoopConfig, RunSummary, TickRecord
from uivnav.deploy.pwm import DOFS, PwmCommand, PwmConfig, pwm_to_command
from uivnav.deploy.sources import FrameSource
from uivnav.deploy.vehicle import VehicleInterface, VehicleStatus
from uivnav.errors import UivnavError

ENCODINGS = ("rgb8", "bgr8", "mono8")


def ros2_import_error() -> str | None:
    """None when rclpy and the message packages import, else why not (for skips and errors)."""
    try:
        import geometry_msgs.msg  # noqa: F401
        import rclpy  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
        import std_msgs.msg  # noqa: F401
    except ImportError as exc:
        return (
            f"ROS 2 Python packages are not installed ({exc}); install the 'ros2' extra "
            "(ros-rclpy, ros-rmw-fastrtps-cpp, ros-sensor-msgs, ros-geometry-msgs, ros-std-msgs)"
        )
    return None


def _require_ros2() -> None:
    err = ros2_import_error()
    if err:
        raise UivnavError(err)


def image_to_rgb(msg) -> np.ndarray:
    """sensor_msgs/Image → RGB uint8 (H, W, 3); other encodings are an error naming them."""
    if msg.encoding not in ENCODINGS:
        raise UivnavError(f"image encoding {msg.encoding!r} unsupported; use one of {ENCODINGS}")
    ch = 1 if msg.encoding == "mono8" else 3
    buf = np.frombuffer(bytes(msg.data), np.uint8)
    if msg.step < msg.width * ch or buf.size < msg.step * msg.height:
        raise UivnavError(
            f"image of {msg.width}×{msg.height} has {buf.size} bytes (step {msg.step})"
        )
    arr = buf[: msg.step * msg.height].reshape(msg.height, msg.step)[:, : msg.width * ch]
    arr = arr.reshape(msg.height, msg.width, ch)
    if ch == 1:
        arr = np.repeat(arr, 3, axis=2)
    elif msg.encoding == "bgr8":
        arr = arr[:, :, ::-1]
    return np.ascontiguousarray(arr)


def rgb_to_image(rgb: np.ndarray, stamp=None, frame_id: str = "camera"):
    """RGB uint8 (H, W, 3) → sensor_msgs/Image (rgb8)."""
    from sensor_msgs.msg import Image

    rgb = np.ascontiguousarray(rgb, np.uint8)
    msg = Image()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(rgb.shape[0]), int(rgb.shape[1])
    msg.encoding = "rgb8"
    msg.is_bigendian = 0
    msg.step = msg.width * 3
    msg.data = rgb.tobytes()
    return msg


class RosImageSource(FrameSource):
    """Newest frame of a sensor_msgs/Image topic. Without a ``node`` it makes and spins its own
    (for ``uivnav deploy --source ros2:/topic``)."""

    name = "ros2"

    def __init__(self, topic: str, node=None) -> None:
        if not topic or not (topic[0] in "/~" or topic[0].isalpha()):
            raise UivnavError(f"ROS 2 image topic {topic!r} is not a topic name")
        self.topic = topic
        self._node = node
        self._own = None
        self._lock = threading.Lock()
        self._latest: tuple[float, np.ndarray] | None = None
        self.error = ""

    def open(self) -> None:
        _require_ros2()
        from sensor_msgs.msg import Image

        if self._node is None:
            self._own = _OwnNode("uivnav_camera")
            self._node = self._own.node
        self._node.create_subscription(Image, self.topic, self._on_image, 1)

    def _on_image(self, msg) -> None:
        try:
            rgb = image_to_rgb(msg)
        except UivnavError as exc:
            self.error = str(exc)
            return
        with self._lock:
            self._latest = (time.monotonic(), rgb)

    def read(self) -> tuple[float, np.ndarray] | None:
        with self._lock:
            return self._latest

    def close(self) -> None:
        if self._own is not None:
            self._own.close()
            self._own = None


class RosTopicVehicle(VehicleInterface):
    """A 'vehicle' that publishes ``cmd_vel`` (ν per DOF) instead of driving an autopilot."""

    name = "ros2"

    def __init__(self, node, pwm_config: PwmConfig) -> None:
        from geometry_msgs.msg import Twist

        self.node = node
        self.pwm_config = pwm_config
        self._pub = node.create_publisher(Twist, "~/cmd_vel", 10)
        self._armed = False
        self.mode = "ros2"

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
        return VehicleStatus(connected=True, heartbeat_age_s=0.0, armed=self._armed, mode=self.mode)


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


class _OwnNode:
    """An rclpy context + node + executor spinning in a daemon thread."""

    def __init__(self, name: str, args: list[str] | None = None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        rclpy.init(args=args, context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except (ExternalShutdownException, RuntimeError):
            return

    def close(self) -> None:
        self.context.try_shutdown()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()


@dataclass(frozen=True)
class Ros2Config:
    """What ``uivnav ros2`` needs; ROS parameters of the same names override it at start."""

    image_topic: str = "/camera/image_raw"
    loop: LoopConfig = field(default_factory=lambda: LoopConfig(mode=None))
    ros_args: tuple[str, ...] = ()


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
    _require_ros2()
    own = _OwnNode("uivnav", list(cfg.ros_args) or None)
    try:
        topic, loop_cfg = _apply_parameters(own.node, cfg)
        source = RosImageSource(topic, node=own.node)
        vehicle = RosTopicVehicle(own.node, loop_cfg.pwm)
        loop = DeployLoop(source, navigator, vehicle, loop_cfg, [RosPublisher(own.node)])
        return loop.run()
    finally:
        own.close()
