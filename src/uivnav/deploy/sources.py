"""Frame sources for the deploy loop, all with one interface: ``read() -> (t, rgb) | None``.

``read`` never blocks: it returns the newest frame with the ``time.monotonic()`` time at which
it arrived (so the loop can tell a frozen camera from a live one), or None before the first
frame. Live sources (simulator, video device/stream, BlueOS) grab frames in a background
thread. Finite sources (a video file, a folder of images) set ``finished`` once they run out.

Spec strings (:func:`make_source`): ``sim:HOST:PORT`` or ``sim:PORT`` (the ``uivnav
sim-vehicle`` camera over HTTP, see :mod:`uivnav.deploy.sim_vehicle`), ``folder:DIR``,
``blueos`` / ``blueos:PORT`` (RTP H.264 on UDP, default 5600, through OpenCV's GStreamer
backend), ``ros2:/topic`` (sensor_msgs/Image), an integer (a camera device index), a
``/dev/video*`` path, a video file, or a stream URL (``rtsp://``, ``http://`` …) for OpenCV.

Frames that are not the navigator's size are an error, unless resizing is asked for
(:func:`conform_frame`): then the frame is centre-cropped to the target aspect ratio and
resized with area interpolation.
"""

from __future__ import annotations

import http.client
import json
import logging
import re
import threading
import time
from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

from uivnav.deploy.ros2_msgs import OwnNode, check_topic, image_to_rgb, require_ros2
from uivnav.errors import UivnavError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
OPEN_TIMEOUT_MS = 3000
BLUEOS_PORT = 5600


class FrameSource(ABC):
    """A camera: ``open`` (UivnavError if it cannot), ``read`` (newest frame), ``close``."""

    name = "source"

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def read(self) -> tuple[float, np.ndarray] | None: ...

    def close(self) -> None:  # noqa: B027 - optional hook, most sources hold nothing
        """Release the camera (idempotent)."""

    @property
    def finished(self) -> bool:
        """True once a finite source has delivered its last frame."""
        return False

    @property
    def warnings(self) -> tuple[str, ...]:
        """Standing facts about the source worth one warning each (the loop says them)."""
        return ()

    def __enter__(self) -> FrameSource:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def conform_frame(rgb, width: int, height: int, resize: bool) -> np.ndarray:
    """Check a frame is uint8 H×W×3 of the expected size, or centre-crop + resize it."""
    arr = np.asarray(rgb)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
        raise UivnavError(
            f"frames must be uint8 H×W×3 RGB, got dtype {arr.dtype} shape {tuple(arr.shape)}"
        )
    h, w = arr.shape[:2]
    if (w, h) == (width, height):
        return arr
    if not resize:
        raise UivnavError(
            f"frame is {w}×{h} px but the navigator expects {width}×{height}; "
            "pass --resize to centre-crop and resize frames"
        )
    import cv2

    target = width / height
    if w / h > target:  # too wide: crop columns
        cw = max(1, round(h * target))
        x0 = (w - cw) // 2
        arr = arr[:, x0 : x0 + cw]
    else:
        ch = max(1, round(w / target))
        y0 = (h - ch) // 2
        arr = arr[y0 : y0 + ch]
    return np.ascontiguousarray(cv2.resize(arr, (width, height), interpolation=cv2.INTER_AREA))


class _ThreadedSource(FrameSource):
    """Base for sources that grab in a background thread and keep the newest frame."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: tuple[float, np.ndarray] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._done = False
        self.error: str = ""

    def _start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-grab", daemon=True)
        self._thread.start()

    def _publish(self, rgb: np.ndarray) -> None:
        with self._lock:
            self._latest = (time.monotonic(), rgb)

    def read(self) -> tuple[float, np.ndarray] | None:
        with self._lock:
            return self._latest

    @property
    def finished(self) -> bool:
        return self._done

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    @abstractmethod
    def _run(self) -> None: ...


class SimFrameSource(_ThreadedSource):
    """Polls ``GET /frame?after=SEQ`` on a ``uivnav sim-vehicle`` (PNG, 204 when unchanged)."""

    name = "sim"

    def __init__(self, host: str = "127.0.0.1", port: int = 5760, poll_hz: float = 20.0):
        super().__init__()
        if not 0 < int(port) < 65536:
            raise UivnavError(f"sim frame port must be 1..65535, got {port!r}")
        self.host, self.port, self.poll_hz = host, int(port), poll_hz
        self.info: dict = {}
        self._seq = -1

    def _get(self, conn: http.client.HTTPConnection, path: str):
        conn.request("GET", path)
        resp = conn.getresponse()
        return resp, resp.read()

    def open(self) -> None:
        conn = http.client.HTTPConnection(self.host, self.port, timeout=2.0)
        try:
            resp, body = self._get(conn, "/info")
            if resp.status != 200:
                raise OSError(f"HTTP {resp.status}")
            self.info = json.loads(body)
        except (OSError, ValueError, http.client.HTTPException) as exc:
            raise UivnavError(
                f"no sim-vehicle camera at http://{self.host}:{self.port}/info ({exc})"
            ) from None
        finally:
            conn.close()
        self._start()

    def _run(self) -> None:
        import cv2

        conn = http.client.HTTPConnection(self.host, self.port, timeout=1.0)
        while not self._stop.is_set():
            try:
                resp, body = self._get(conn, f"/frame?after={self._seq}")
                if resp.status == 200:
                    bgr = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
                    if bgr is not None:
                        self._seq = int(resp.getheader("X-Frame-Seq", self._seq + 1))
                        self._publish(np.ascontiguousarray(bgr[:, :, ::-1]))
                self.error = ""
            except (OSError, http.client.HTTPException) as exc:
                self.error = f"sim camera: {exc}"
                conn.close()
                conn = http.client.HTTPConnection(self.host, self.port, timeout=1.0)
            self._stop.wait(1.0 / self.poll_hz)
        conn.close()


class OpenCVSource(_ThreadedSource):
    """A video file (replayed at its own frame rate), a camera device, or a stream URL."""

    name = "opencv"

    def __init__(self, spec: str | int, api: int | None = None, fps: float | None = None):
        super().__init__()
        self.spec, self.api, self.fps = spec, api, fps
        self._cap = None
        self._is_file = isinstance(spec, str) and Path(spec).is_file()

    def open(self) -> None:
        import cv2

        if isinstance(self.spec, str) and "://" not in self.spec and not self._is_file:
            if not self.spec.startswith("/dev/") and self.api is None:
                raise UivnavError(f"video file {self.spec!r} does not exist")
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, OPEN_TIMEOUT_MS]
        params += [cv2.CAP_PROP_READ_TIMEOUT_MSEC, OPEN_TIMEOUT_MS]
        api = self.api if self.api is not None else cv2.CAP_ANY
        cap = cv2.VideoCapture(self.spec, api, params)
        if not cap.isOpened():
            cap.release()
            raise UivnavError(f"OpenCV cannot open video source {self.spec!r}")
        if self._is_file and self.fps is None:
            file_fps = cap.get(cv2.CAP_PROP_FPS)
            self.fps = file_fps if 0 < file_fps <= 240 else 25.0
        self._cap = cap
        self._start()

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            ok, bgr = self._cap.read()
            if not ok:
                if self._is_file:
                    self._done = True
                    return
                self.error = f"no frame from {self.spec!r}"
                self._stop.wait(0.05)
                continue
            self._publish(np.ascontiguousarray(bgr[:, :, ::-1]))
            if self.fps:
                next_t += 1.0 / self.fps
                self._stop.wait(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        super().close()
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def gstreamer_available() -> bool:
    """Whether this OpenCV build has the GStreamer backend (from cv2.getBuildInformation())."""
    import cv2

    m = re.search(r"GStreamer:\s*(\w+)", cv2.getBuildInformation())
    return bool(m and m.group(1).upper() == "YES")


def blueos_pipeline(port: int = BLUEOS_PORT) -> str:
    """GStreamer pipeline for BlueOS's RTP H.264 camera stream on UDP ``port``."""
    return (
        f"udpsrc port={int(port)} caps=application/x-rtp,media=video,clock-rate=90000,"
        "encoding-name=H264 ! rtph264depay ! avdec_h264 ! videoconvert ! "
        "video/x-raw,format=BGR ! appsink drop=true max-buffers=1 sync=false"
    )


class BlueOSSource(OpenCVSource):
    """The BlueOS camera stream (RTP H.264 over UDP) through OpenCV's GStreamer backend."""

    name = "blueos"

    def __init__(self, port: int = BLUEOS_PORT):
        if not 0 < int(port) < 65536:
            raise UivnavError(f"BlueOS video port must be 1..65535, got {port!r}")
        import cv2

        super().__init__(blueos_pipeline(port), api=cv2.CAP_GSTREAMER)
        self.port = int(port)

    def open(self) -> None:
        if not gstreamer_available():
            raise UivnavError(
                "the BlueOS stream needs OpenCV built with GStreamer, and this OpenCV has none "
                "(cv2.getBuildInformation() says 'GStreamer: NO'); install an OpenCV with "
                "GStreamer (e.g. Debian's python3-opencv) or point --source at an RTSP URL"
            )
        super().open()


class FolderSource(FrameSource):
    """The images of a folder in name order, one every ``1/fps`` seconds, then finished."""

    name = "folder"

    def __init__(self, folder: str | Path, fps: float = 0.5):
        self.folder = Path(folder)
        if not 0 < fps <= 1000:
            raise UivnavError(f"folder source fps must be in (0, 1000], got {fps!r}")
        self.fps = fps
        self.files: list[Path] = []
        self._t0 = 0.0
        self._index = -1
        self._frame: np.ndarray | None = None

    def open(self) -> None:
        if not self.folder.is_dir():
            raise UivnavError(f"image folder {self.folder} does not exist")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise UivnavError(f"image folder {self.folder} holds no {'/'.join(IMAGE_SUFFIXES)}")
        self._t0 = time.monotonic()

    def _load(self, path: Path) -> np.ndarray:
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(path) as img:
                return np.asarray(img.convert("RGB"))
        except (OSError, UnidentifiedImageError) as exc:
            raise UivnavError(f"image {path} is not readable ({exc})") from None

    def read(self) -> tuple[float, np.ndarray] | None:
        now = time.monotonic()
        index = int((now - self._t0) * self.fps)
        if index >= len(self.files):
            return None
        if index != self._index:
            self._frame = self._load(self.files[index])
            self._index = index
        return now, self._frame

    @property
    def finished(self) -> bool:
        return bool(self.files) and (time.monotonic() - self._t0) * self.fps >= len(self.files)


class RosImageSource(FrameSource):
    """Newest frame of a sensor_msgs/Image topic. Without a ``node`` it makes and spins its own
    (for ``uivnav deploy --source ros2:/topic``).

    The source is pinned to the topic's first publisher (its GID): frames of any other
    publisher on the topic — a second camera driver, a replayed bag, a stranger on the DDS
    domain — are dropped and counted, and said once, so nobody else's frames steer."""

    name = "ros2"

    def __init__(self, topic: str, node=None) -> None:
        self.topic = check_topic(topic, "image")
        self._node = node
        self._own = None
        self._lock = threading.Lock()
        self._latest: tuple[float, np.ndarray] | None = None
        self.error = ""
        self._publisher: bytes | None = None
        self.foreign_frames = 0

    def open(self) -> None:
        require_ros2()
        from sensor_msgs.msg import Image

        if self._node is None:
            self._own = OwnNode("uivnav_camera")
            self._node = self._own.node
        self._node.create_subscription(Image, self.topic, self._on_image, 1)

    def _on_image(self, msg, info) -> None:
        gid = bytes((info.get("publisher_gid") or {}).get("data", b"")) or None
        if self._publisher is None:
            self._publisher = gid
        elif gid != self._publisher:
            self.foreign_frames += 1
            return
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

    @property
    def warnings(self) -> tuple[str, ...]:
        if not self.foreign_frames:
            return ()
        return (
            f"ignoring frames of a second publisher on {self.topic}: the source is pinned to "
            "its first publisher",
        )

    def close(self) -> None:
        if self._own is not None:
            self._own.close()
            self._own = None


def make_source(spec: str, fps: float = 0.5) -> FrameSource:
    """Build a source from its spec string (see the module docstring); ``fps`` paces folders."""
    if not isinstance(spec, str) or not spec.strip():
        raise UivnavError(f"empty frame source spec {spec!r}")
    spec = spec.strip()
    if spec.startswith("sim:"):
        parts = spec[4:].rsplit(":", 1)
        host, port = (parts[0], parts[1]) if len(parts) == 2 else ("127.0.0.1", parts[0])
        if not port.isdigit():
            raise UivnavError(f"sim source {spec!r} must look like sim:127.0.0.1:PORT")
        return SimFrameSource(host or "127.0.0.1", int(port))
    if spec.startswith("folder:"):
        return FolderSource(spec[7:], fps=fps)
    if spec == "blueos" or spec.startswith("blueos:"):
        port = spec[7:] or str(BLUEOS_PORT)
        if not port.isdigit():
            raise UivnavError(f"BlueOS source {spec!r} must look like blueos or blueos:5600")
        return BlueOSSource(int(port))
    if spec.startswith("ros2:"):
        return RosImageSource(spec[5:])
    if spec.isdigit():
        return OpenCVSource(int(spec))
    return OpenCVSource(spec)
