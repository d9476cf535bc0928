"""ROS 2 plumbing shared by the ROS image source and the ``uivnav ros2`` node: the import check
of the optional ``ros2`` extra, sensor_msgs/Image ⇄ RGB conversion, sensor_msgs/Imu → the
autopilot's attitude, and an rclpy node spinning in its own thread. rclpy and the message
packages are imported only when used."""

from __future__ import annotations

import math
import threading

import numpy as np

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


def require_ros2() -> None:
    """Raise a one-line UivnavError when the ``ros2`` extra is missing."""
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


def check_topic(topic: str, what: str) -> str:
    """``topic`` if it is a ROS 2 topic name (absolute, private or relative), else an error."""
    if not isinstance(topic, str) or not topic or not (topic[0] in "/~" or topic[0].isalpha()):
        raise UivnavError(f"ROS 2 {what} topic {topic!r} is not a topic name")
    return topic


def imu_attitude(msg) -> tuple[float, float, float]:
    """sensor_msgs/Imu orientation (REP 103: body x forward, y left, z up in an ENU world) as
    the autopilot reports attitude (:class:`uivnav.deploy.vehicle.VehicleStatus`): roll, pitch
    (nose up positive) and yaw (clockwise from north), radians. A message without an
    orientation (REP 145: covariance[0] = -1) or with a zero or non-finite quaternion is an
    error."""
    if float(msg.orientation_covariance[0]) == -1.0:
        raise UivnavError("IMU message carries no orientation (orientation_covariance[0] = -1)")
    q = msg.orientation
    w, x, y, z = (float(q.w), float(q.x), float(q.y), float(q.z))
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or norm < 1e-6:
        raise UivnavError(f"IMU orientation ({x}, {y}, {z}, {w}) is not a rotation")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch_down = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))  # about y left: nose down
    yaw_ccw_east = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, -pitch_down, math.remainder(math.pi / 2 - yaw_ccw_east, 2 * math.pi)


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


class OwnNode:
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
