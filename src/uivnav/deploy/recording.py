"""MCAP recording of a deploy run (Foxglove and ROS 2 tools read it).

Channels, all JSON with a JSON schema:
- ``/uivnav/ir`` and ``/uivnav/camera``: ``foxglove.CompressedImage`` (PNG bytes, base64 in
  ``data``, as Foxglove's JSON encoding of a bytes field);
- ``/uivnav/tick``: one per control tick — action classes, PWM per DOF, loop state, frame and
  heartbeat age, vehicle mode/armed/attitude, the surge command and the safety layer's state
  (``shield``: pass / turn / hold, interventions so far, corridor clearance, sensors used);
- ``/uivnav/event``: failsafes, state changes and messages (``level``, ``message``).

Crash safety: the file is written in place, one zstd chunk (with its message index) per tick
and per event, each handed to the OS as soon as it is complete, so a killed process leaves
every finished tick readable and at most the tick being written torn; it is fsync'd at most
every :data:`FSYNC_S` (a power cut loses at most that much; an fsync per tick would stall a
5 Hz loop on an SD card). Closing writes the summary (chunk indexes, statistics) and footer,
so tools seek in the file. An existing file of the same name is kept as ``NAME.1.mcap`` (the
first free number), never overwritten. :func:`check_recording` says what a file holds and
whether it was closed; :func:`repair_recording` rewrites one that was not into a clean one.
"""

from __future__ import annotations

import base64
import fcntl
import io
import json
import logging
import math
import os
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError

log = logging.getLogger(__name__)

FSYNC_S = 1.0  # fsync the recording at most this often (s); every tick goes to the OS at once
MAGIC = b"\x89MCAP0\r\n"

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


def _fsync_dir(folder: Path) -> None:
    """Make a file's creation or rename in ``folder`` survive a power cut."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _keep_earlier(path: Path) -> Path | None:
    """Move an existing ``NAME.mcap`` to the first free ``NAME.N.mcap``; the new name or None."""
    if not os.path.lexists(path):
        return None
    if not path.is_file():
        raise UivnavError(f"recording {path} exists and is not a file")
    with open(path, "rb") as fh:
        if _recording_now(fh):
            raise UivnavError(f"recording {path} is being written by another run now")
    n = 1
    while os.path.lexists(kept := path.with_name(f"{path.stem}.{n}.mcap")):
        n += 1
    os.rename(path, kept)
    return kept


class Recorder:
    """Writes one MCAP file; ``with Recorder(path) as rec: rec.tick(...); rec.event(...)``.

    While open, the file holds an exclusive ``flock`` (so ``--repair`` leaves a live one be)."""

    def __init__(self, path: str | Path, record_camera: bool = True) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise UivnavError(f"recording {self.path} must end in .mcap")
        self.record_camera = record_camera
        self.kept: Path | None = None  # where an earlier file of this name went
        self._file = None
        self._writer = None
        self._channels: dict[str, int] = {}
        self._synced = -math.inf  # the first flush fsyncs (the header)
        self.count = 0

    def __enter__(self) -> Recorder:
        from mcap.writer import Writer

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.kept = _keep_earlier(self.path)
            self._file = open(self.path, "xb")  # closed in __exit__
            fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            _fsync_dir(self.path.parent)
        except OSError as exc:
            if self._file is not None:  # made but not ours to write: nothing half left
                self._file.close()
                self._file = None
                self.path.unlink(missing_ok=True)
            raise UivnavError(f"cannot write recording {self.path}: {exc}") from None
        if self.kept is not None:
            log.warning("recording: kept the earlier %s as %s", self.path, self.kept.name)
        self._writer = Writer(self._file)  # chunked (zstd): one chunk per flush, indexed
        self._writer.start(profile="", library="uivnav")
        for topic, schema in TOPICS.items():
            sid = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        self._flush()
        return self

    def __exit__(self, *exc) -> None:
        if self._writer is not None:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            self._writer = None

    def _flush(self) -> None:
        """End the chunk in progress and hand it to the OS; fsync at most every FSYNC_S."""
        self._writer.flush()
        now = time.monotonic()
        if now - self._synced >= FSYNC_S:
            os.fsync(self._file.fileno())
            self._synced = now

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
        """Log one control tick (the dict of :class:`uivnav.deploy.loop.TickRecord`) as one
        chunk: after a crash a tick is there whole or not at all."""
        t_ns = time.time_ns()
        if frame is not None and self.record_camera:
            self.image("/uivnav/camera", frame, t_ns)
        if ir is not None:
            self.image("/uivnav/ir", ir, t_ns)
        self._write("/uivnav/tick", {k: _finite(v) for k, v in record.items()}, t_ns)
        self._flush()

    def event(self, level: str, message: str) -> None:
        self._write("/uivnav/event", {"level": level, "message": message})
        self._flush()


@dataclass
class _Scan:
    """How far a file reads: ``end`` bytes of whole records; ``closed``: footer and magic."""

    size: int
    end: int = 0
    closed: bool = False
    summary: bool = False  # the footer points to a summary section


def _records(fh, scan: _Scan) -> Iterator:
    """The records of an MCAP file in order, chunks opened, up to the footer or the first
    record that is incomplete or does not decode (a torn tail)."""
    from mcap.opcode import Opcode
    from mcap.records import Chunk, Footer
    from mcap.stream_reader import StreamReader, breakup_chunk

    if fh.read(len(MAGIC)) != MAGIC:
        raise UivnavError(
            f"recording {fh.name} is {'empty' if scan.size == 0 else 'not an MCAP file'}"
        )
    scan.end = len(MAGIC)
    known = {int(o) for o in Opcode}
    while len(head := fh.read(9)) == 9:
        opcode, length = struct.unpack("<BQ", head)
        if length > scan.size - scan.end - 9:
            return  # runs past the end of the file
        raw = head + fh.read(length)
        scan_end = scan.end + len(raw)
        if opcode not in known:  # another tool's own record: skipped
            scan.end = scan_end
            continue
        try:
            record = next(StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True).records)
            inner = (
                breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            )
        except Exception:  # any decoder's error on damaged bytes is where the whole part ends
            return
        scan.end = scan_end
        yield from inner
        if isinstance(record, Footer):
            scan.closed = fh.read(len(MAGIC)) == MAGIC
            scan.summary = record.summary_start != 0
            return


def _messages(fh, scan: _Scan) -> Iterator:
    """(schema, channel, message) of every whole message, in file order."""
    from mcap.records import Channel, Message, Schema

    schemas, channels = {}, {}
    for record in _records(fh, scan):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message) and record.channel_id in channels:
            channel = channels[record.channel_id]
            yield schemas.get(channel.schema_id), channel, record


def _open(path: Path):
    """``path`` opened for reading, and its size; one-line errors where it cannot be."""
    if not path.exists():
        raise UivnavError(f"recording {path} does not exist")
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise UivnavError(f"cannot read recording {path}: {exc.strerror}") from None
    return fh, _Scan(os.fstat(fh.fileno()).st_size)


def _recording_now(fh) -> bool:
    """Whether a :class:`Recorder` is writing this file now (it holds the lock)."""
    try:
        fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    fcntl.flock(fh, fcntl.LOCK_UN)
    return False


def read_recording(path: str | Path) -> dict[str, list[dict]]:
    """All messages of a recording, decoded, per topic in file order (images keep base64
    ``data``); of a file that was not closed, every whole message before the torn tail."""
    fh, scan = _open(Path(path))
    out: dict[str, list[dict]] = {}
    with fh:
        for _schema, channel, message in _messages(fh, scan):
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def _utc(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns / 1e9, UTC).isoformat(timespec="milliseconds")


def check_recording(path: str | Path) -> dict:
    """What a recording holds: channels and message counts, ticks, first/last time, events,
    and its state — ``closed`` (summary and footer), ``recording`` (a Recorder has it open),
    ``unclosed`` (whole records, no footer) or ``torn`` (and an unfinished record after)."""
    path = Path(path)
    topics: dict[str, dict] = {}
    ticks, events, times = [], [], []
    fh, scan = _open(path)
    with fh:
        live = _recording_now(fh)
        for schema, channel, message in _messages(fh, scan):
            entry = topics.setdefault(
                channel.topic,
                {
                    "schema": schema.name if schema else "",
                    "encoding": channel.message_encoding,
                    "messages": 0,
                },
            )
            entry["messages"] += 1
            times.append(message.log_time)
            if channel.topic == "/uivnav/tick":
                ticks.append(json.loads(message.data).get("tick"))
            elif channel.topic == "/uivnav/event":
                events.append((message.log_time, json.loads(message.data)))
    state = "closed" if scan.closed else "recording" if live else "unclosed"
    if state == "unclosed" and scan.end < scan.size:
        state = "torn"
    t0, t1 = min(times, default=0), max(times, default=0)
    return {
        "path": str(path),
        "bytes": scan.size,
        "state": state,
        "summary": scan.summary,
        "torn_bytes": 0 if scan.closed else scan.size - scan.end,
        "messages": len(times),
        "channels": topics,
        "ticks": len(ticks),
        "first_tick": ticks[0] if ticks else None,
        "last_tick": ticks[-1] if ticks else None,
        "start": _utc(t0) if times else None,
        "end": _utc(t1) if times else None,
        "duration_s": (t1 - t0) / 1e9,
        "failsafes": sum(str(e.get("message")).startswith("failsafe") for _, e in events),
        "events": [
            {"t_s": round((t - t0) / 1e9, 3), "level": e.get("level"), "message": e.get("message")}
            for t, e in events
        ],
    }


_STATES = {
    "closed": "closed cleanly (summary and footer: tools seek in it)",
    "recording": "being recorded now (a deploy run has it open)",
    "unclosed": "not closed (killed or lost power): no summary or footer; every record is whole "
    "(--repair adds them)",
    "torn": "not closed (killed or lost power): no summary or footer, and a torn tail of "
    "{torn_bytes} bytes (--repair keeps every whole message and closes it)",
}


def format_check(report: dict) -> str:
    """The human-readable text of a :func:`check_recording` (or repair) report."""
    r = report
    ticks = f"{r['ticks']} ticks" + (f" ({r['first_tick']}–{r['last_tick']})" if r["ticks"] else "")
    lines = [
        f"{r['path']}: {r['bytes']} bytes, {r['messages']} messages, {ticks}",
        f"  state: {_STATES[r['state']].format(**r)}",
    ]
    if r.get("repaired"):
        kept, dropped = r["repaired"]["messages"], r["repaired"]["dropped_bytes"]
        lines.append(f"  repaired: kept {kept} messages, dropped {dropped} torn bytes")
    if r["start"]:
        lines.append(f"  time: {r['start']} → {r['end']} ({r['duration_s']:.1f} s)")
    lines.append("  channels:" if r["channels"] else "  channels: none")
    width = max((len(t) for t in r["channels"]), default=0)
    for topic, c in r["channels"].items():
        lines.append(f"    {topic:<{width}}  {c['messages']:>6}  {c['schema']} ({c['encoding']})")
    lines.append(f"  events: {len(r['events'])}, {r['failsafes']} failsafe(s)")
    lines += [f"    +{e['t_s']:.1f} s  {e['level']}: {e['message']}" for e in r["events"]]
    return "\n".join(lines)


def repair_recording(path: str | Path) -> dict:
    """Rewrite a recording that was not closed into a clean one — every whole message, with a
    summary and footer — atomically (a temporary file beside, then renamed over it). Returns
    :func:`check_recording` of the result, with ``repaired``: messages kept and torn bytes
    dropped, or None where the file was closed already."""
    from mcap.records import Header
    from mcap.writer import Writer

    path = Path(path)
    before = check_recording(path)
    if before["state"] == "recording":
        raise UivnavError(f"recording {path} is being recorded now; repair it afterwards")
    if before["state"] == "closed":
        return {**before, "repaired": None}
    tmp = path.with_name(f".{path.name}.tmp")
    fh, scan = _open(path)
    with fh:
        header = next(_records(fh, _Scan(scan.size)), None)
        if not isinstance(header, Header):
            header = Header(profile="", library="uivnav")
        fh.seek(0)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        try:
            with open(tmp, "wb") as out:
                writer = Writer(out)
                writer.start(profile=header.profile, library=header.library)
                for schema, channel, message in _messages(fh, scan):
                    if schema is not None and schema.id not in schema_ids:
                        schema_ids[schema.id] = writer.register_schema(
                            schema.name, schema.encoding, schema.data
                        )
                    if channel.id not in channel_ids:
                        channel_ids[channel.id] = writer.register_channel(
                            channel.topic,
                            channel.message_encoding,
                            schema_ids.get(channel.schema_id, 0),
                            channel.metadata,
                        )
                    writer.add_message(
                        channel_ids[channel.id],
                        log_time=message.log_time,
                        data=message.data,
                        publish_time=message.publish_time,
                        sequence=message.sequence,
                    )
                writer.finish()
                out.flush()
                os.fsync(out.fileno())
            os.replace(tmp, path)
            _fsync_dir(path.parent)
        except BaseException as exc:
            tmp.unlink(missing_ok=True)
            if isinstance(exc, OSError):
                raise UivnavError(f"cannot write {path}: {exc.strerror}") from None
            raise
    repaired = {"messages": before["messages"], "dropped_bytes": before["torn_bytes"]}
    return {**check_recording(path), "repaired": repaired}


def decode_image(msg: dict) -> np.ndarray:
    """RGB array of one ``foxglove.CompressedImage`` JSON message."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(msg["data"]), np.uint8), cv2.IMREAD_COLOR)
    return bgr[:, :, ::-1].copy()
