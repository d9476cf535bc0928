"""MCAP recording of a deploy run (Foxglove and ROS 2 tools read it).

Channels, all JSON with a JSON schema:
- ``/uivnav/ir`` and ``/uivnav/camera``: ``foxglove.CompressedImage`` (PNG bytes, base64 in
  ``data``, as Foxglove's JSON encoding of a bytes field);
- ``/uivnav/tick``: one per control tick — action classes, PWM per DOF, loop state, frame and
  heartbeat age, vehicle mode/armed/attitude, the surge command and the safety layer's state
  (``shield``: pass / turn / hold, interventions so far, corridor clearance, sensors used);
- ``/uivnav/event``: failsafes, state changes and messages (``level``, ``message``).

The file is written to ``NAME.tmp`` and moved into place when the recorder closes.
"""

from __future__ import annotations

import base64
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError

_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
_TICK_SCHEMA = {
    "title": "uivnav.Tick",
    "type": "object",
    "properties": {
        "tick": {"type": "integer"},
        "t": {"type": "number"},
        "state": {"type": "string"},
        "yaw_class": {"type": ["integer", "null"]},
        "pitch_class": {"type": ["integer", "null"]},
        "pwm": {"type": "object"},
        "frame_age_s": {"type": ["number", "null"]},
        "heartbeat_age_s": {"type": ["number", "null"]},
        "armed": {"type": "boolean"},
        "mode": {"type": "string"},
        "attitude": {"type": ["array", "null"]},
        "surge": {"type": ["number", "null"]},
        "shield": {"type": ["object", "null"]},
    },
}
_EVENT_SCHEMA = {
    "title": "uivnav.Event",
    "type": "object",
    "properties": {"level": {"type": "string"}, "message": {"type": "string"}},
}
TOPICS = {
    "/uivnav/ir": _IMAGE_SCHEMA,
    "/uivnav/camera": _IMAGE_SCHEMA,
    "/uivnav/tick": _TICK_SCHEMA,
    "/uivnav/event": _EVENT_SCHEMA,
}


def png_bytes(rgb: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(np.asarray(rgb)[:, :, ::-1]))
    if not ok:
        raise UivnavError("could not encode a frame as PNG")
    return buf.tobytes()


def _finite(value):
    """JSON has no inf/NaN: map them to None (recursively through lists and dicts)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value


class Recorder:
    """Writes one MCAP file; ``with Recorder(path) as rec: rec.tick(...); rec.event(...)``."""

    def __init__(self, path: str | Path, record_camera: bool = True) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise UivnavError(f"recording {self.path} must end in .mcap")
        self.record_camera = record_camera
        self._tmp = self.path.with_name(self.path.name + ".tmp")
        self._file = None
        self._writer = None
        self._channels: dict[str, int] = {}
        self.count = 0

    def __enter__(self) -> Recorder:
        from mcap.writer import Writer

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self._tmp, "wb")  # closed in __exit__
        except OSError as exc:
            raise UivnavError(f"cannot write recording {self.path}: {exc}") from None
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="uivnav")
        for topic, schema in TOPICS.items():
            sid = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        return self

    def __exit__(self, *exc) -> None:
        if self._writer is not None:
            self._writer.finish()
            self._file.close()
            os.replace(self._tmp, self.path)
            self._writer = None

    def _write(self, topic: str, payload: dict, t_ns: int | None = None) -> None:
        t_ns = time.time_ns() if t_ns is None else t_ns
        data = json.dumps(payload).encode()
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=data, publish_time=t_ns)
        self.count += 1

    def image(self, topic: str, rgb: np.ndarray, t_ns: int | None = None) -> None:
        t_ns = time.time_ns() if t_ns is None else t_ns
        msg = {
            "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
            "frame_id": "camera",
            "data": base64.b64encode(png_bytes(rgb)).decode("ascii"),
            "format": "png",
        }
        self._write(topic, msg, t_ns)

    def tick(self, record: dict, frame: np.ndarray | None, ir: np.ndarray | None) -> None:
        """Log one control tick (the dict of :class:`uivnav.deploy.loop.TickRecord`)."""
        t_ns = time.time_ns()
        if frame is not None and self.record_camera:
            self.image("/uivnav/camera", frame, t_ns)
        if ir is not None:
            self.image("/uivnav/ir", ir, t_ns)
        self._write("/uivnav/tick", {k: _finite(v) for k, v in record.items()}, t_ns)

    def event(self, level: str, message: str) -> None:
        self._write("/uivnav/event", {"level": level, "message": message})


def read_recording(path: str | Path) -> dict[str, list[dict]]:
    """All messages of a recording, decoded, per topic (images keep base64 ``data``)."""
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise UivnavError(f"recording {path} does not exist")
    out: dict[str, list[dict]] = {}
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def decode_image(msg: dict) -> np.ndarray:
    """RGB array of one ``foxglove.CompressedImage`` JSON message."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(msg["data"]), np.uint8), cv2.IMREAD_COLOR)
    return bgr[:, :, ::-1].copy()
