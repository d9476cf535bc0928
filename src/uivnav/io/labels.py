"""``labels.csv`` of a dataset folder: append-only, crash-safe, multi-annotator.

Columns (docs/design.md): ``frame_id, yaw_class, pitch_class, source, annotator, time``.
``source`` is ``human`` (the GUI) or ``expert`` (``uivnav autolabel``); ``time`` is ISO 8601 UTC.

History is never rewritten. Every append takes an exclusive ``flock`` on the file, writes whole
lines in one ``write`` and ``fsync``\\ s, so a crash can at worst leave the *last* line torn; the
next append first ends such a line, and the reader reports it instead of keeping it. Earlier rows
are never touched. Undo is an appended **retraction row**: ``source = undo`` with empty classes,
which withdraws that annotator's label of that frame. Per annotator and frame the latest row
wins; when it is a retraction the frame is unlabelled for that annotator again. Use
:func:`label_table` (not a bare ``pandas.read_csv``) to get the labels that are in force.
"""

from __future__ import annotations

import csv
import io
import logging
import os
import re
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from uivnav.actions import N_CLASSES
from uivnav.errors import UivnavError
from uivnav.files import append_locked
from uivnav.io.layout import LABELS_FILE, check_frame_id, frame_id_problem

log = logging.getLogger(__name__)

COLUMNS = ("frame_id", "yaw_class", "pitch_class", "source", "annotator", "time")
SOURCES = ("human", "expert")
UNDO = "undo"
EXPERT_ANNOTATOR = "expert"
_ANNOTATOR_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}$")
_HEADER = ",".join(COLUMNS)


def now_iso() -> str:
    """The current UTC time as ISO 8601 with milliseconds."""
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def check_annotator(name: str) -> str:
    """An annotator name: 1–64 of letters, digits and ``_ . @ -``, starting with a letter/digit."""
    if not isinstance(name, str) or not _ANNOTATOR_RE.match(name):
        raise UivnavError(
            f"annotator name {name!r} is not valid: use 1-64 letters, digits or _ . @ - "
            "(starting with a letter or digit)"
        )
    return name


def check_class(value, axis: str) -> int:
    """A yaw or pitch class id in ``0..6``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise UivnavError(f"{axis} class {value!r} is not an integer in 0..{N_CLASSES - 1}")
    if not 0 <= int(value) < N_CLASSES:
        raise UivnavError(f"{axis} class {value!r} is outside 0..{N_CLASSES - 1}")
    return int(value)


@dataclass(frozen=True)
class LabelRow:
    """One row of labels.csv; a retraction has ``source == "undo"`` and no classes."""

    frame_id: str
    yaw_class: int | None
    pitch_class: int | None
    source: str
    annotator: str
    time: str
    line: int = 0  # 1-based line in the file (0: not written yet)

    @property
    def is_retraction(self) -> bool:
        return self.source == UNDO

    def fields(self) -> list[str]:
        def cls(v):
            return "" if v is None else str(v)

        return [
            self.frame_id,
            cls(self.yaw_class),
            cls(self.pitch_class),
            self.source,
            self.annotator,
            self.time,
        ]


def make_label(
    frame_id: str,
    yaw_class: int,
    pitch_class: int,
    source: str,
    annotator: str,
    time: str | None = None,
) -> LabelRow:
    """A validated label row (out-of-range class, bad source or annotator → UivnavError)."""
    if source not in SOURCES:
        raise UivnavError(f"label source {source!r} must be one of {SOURCES}")
    return LabelRow(
        check_frame_id(frame_id),
        check_class(yaw_class, "yaw"),
        check_class(pitch_class, "pitch"),
        source,
        check_annotator(annotator),
        time or now_iso(),
    )


def make_retraction(frame_id: str, annotator: str, time: str | None = None) -> LabelRow:
    """A row withdrawing ``annotator``'s label of ``frame_id``."""
    return LabelRow(
        check_frame_id(frame_id), None, None, UNDO, check_annotator(annotator), time or now_iso()
    )


# --- reading ----------------------------------------------------------------------------------


@dataclass
class LabelFile:
    """What could be read from a labels.csv: the rows that parse and a report of the rest."""

    rows: list[LabelRow] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    lines: int = 0


def _parse_row(text: str, line: int) -> LabelRow:
    try:
        fields = next(csv.reader([text]))
    except (csv.Error, StopIteration):
        raise ValueError("not a CSV row") from None
    if len(fields) != len(COLUMNS):
        raise ValueError(f"{len(fields)} fields, expected {len(COLUMNS)}")
    frame_id, yaw, pitch, source, annotator, time = fields
    problem = frame_id_problem(frame_id)
    if problem:
        raise ValueError(problem)
    if not _ANNOTATOR_RE.match(annotator):
        raise ValueError(f"bad annotator {annotator!r}")
    try:
        datetime.fromisoformat(time)
    except ValueError:
        raise ValueError(f"bad time {time!r}") from None
    if source == UNDO:
        if yaw or pitch:
            raise ValueError("an undo row must have empty classes")
        return LabelRow(frame_id, None, None, UNDO, annotator, time, line)
    if source not in SOURCES:
        raise ValueError(f"bad source {source!r}")
    classes = []
    for name, value in (("yaw_class", yaw), ("pitch_class", pitch)):
        if not value.isdigit() or not 0 <= int(value) < N_CLASSES:
            raise ValueError(f"{name} {value!r} is not in 0..{N_CLASSES - 1}")
        classes.append(int(value))
    return LabelRow(frame_id, classes[0], classes[1], source, annotator, time, line)


def parse_labels(data: bytes) -> LabelFile:
    """Parse labels.csv bytes; malformed and truncated lines are reported by line number."""
    out = LabelFile()
    lines = data.split(b"\n")
    complete = len(lines) - 1  # the piece after the last newline is not a complete line
    if lines[-1]:
        out.problems.append(f"line {complete + 1}: truncated (no line end), ignored")
    out.lines = complete
    for i, raw in enumerate(lines[:complete], start=1):
        raw = raw.rstrip(b"\r")
        if not raw.strip():
            continue
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            out.problems.append(f"line {i}: not UTF-8 text, ignored")
            continue
        if i == 1 and text == _HEADER:
            continue
        try:
            out.rows.append(_parse_row(text, i))
        except ValueError as exc:
            what = "not the header " + _HEADER if i == 1 else str(exc)
            out.problems.append(f"line {i}: {what}, ignored")
    return out


def read_labels(path: str | Path) -> LabelFile:
    """Read a labels.csv (a missing file is an empty one)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return LabelFile()
    except OSError as exc:
        raise UivnavError(f"cannot read {str(path)!r} ({exc.strerror})") from None
    return parse_labels(data)


# --- writing ----------------------------------------------------------------------------------


def _encode(rows: Iterable[LabelRow]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    for row in rows:
        writer.writerow(row.fields())
    return buf.getvalue().encode("utf-8")


def append_labels(path: str | Path, rows: Sequence[LabelRow]) -> os.stat_result:
    """Append rows under an exclusive lock, fsync'd; returns the file's stat after writing.

    A missing file is created with the header; a torn last line (from a crash) is ended first so
    the new rows stay intact.
    """
    payload = _encode(rows)
    header = (_HEADER + "\n").encode()
    return append_locked(path, lambda first: payload if first else header + payload)


# --- what is in force -------------------------------------------------------------------------


def live_labels(rows: Iterable[LabelRow]) -> dict[tuple[str, str], LabelRow]:
    """``(annotator, frame_id) -> row`` of the labels in force (latest row, not retracted)."""
    latest: dict[tuple[str, str], LabelRow] = {}
    for row in rows:
        latest[(row.annotator, row.frame_id)] = row
    return {k: r for k, r in latest.items() if not r.is_retraction}


def by_annotator(rows: Iterable[LabelRow]) -> dict[str, dict[str, LabelRow]]:
    """``annotator -> frame_id -> row`` of the labels in force."""
    out: dict[str, dict[str, LabelRow]] = {}
    for (annotator, frame_id), row in live_labels(rows).items():
        out.setdefault(annotator, {})[frame_id] = row
    return out


def label_table(root: str | Path, annotator: str | None = None):
    """The labels in force as a pandas DataFrame (columns :data:`COLUMNS`, file order).

    One row per annotator and frame (all annotators unless ``annotator`` is given). Unreadable
    lines are skipped with a logged warning; ``uivnav labels stats`` lists them.
    """
    import pandas as pd

    lf = read_labels(Path(root) / LABELS_FILE)
    if lf.problems:
        log.warning(
            "%s: %d unreadable line(s) ignored, first: %s",
            Path(root) / LABELS_FILE,
            len(lf.problems),
            lf.problems[0],
        )
    live = sorted(live_labels(lf.rows).values(), key=lambda r: r.line)
    if annotator is not None:
        live = [r for r in live if r.annotator == annotator]
    df = pd.DataFrame([r.fields() for r in live], columns=list(COLUMNS))
    return df.astype({"yaw_class": "int64", "pitch_class": "int64", "frame_id": str})


class LabelStore:
    """A dataset's labels.csv kept in memory, re-read whenever another process has written it.

    Safe for several threads (one lock) and several processes (``flock`` on every append).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._sig: tuple | None = None
        self._file = LabelFile()
        self._live: dict[str, dict[str, LabelRow]] = {}
        self.refresh()

    @staticmethod
    def _signature(st: os.stat_result | None) -> tuple | None:
        return None if st is None else (st.st_ino, st.st_size, st.st_mtime_ns)

    def _stat(self) -> os.stat_result | None:
        try:
            return self.path.stat()
        except FileNotFoundError:
            return None

    def refresh(self) -> None:
        """Re-read the file if it changed since the last read or write."""
        with self._lock:
            self._refresh_locked()

    def _refresh_locked(self) -> None:
        sig = self._signature(self._stat())
        if sig != self._sig:
            self._file = read_labels(self.path)
            self._live = by_annotator(self._file.rows)
            self._sig = sig

    @property
    def problems(self) -> list[str]:
        return list(self._file.problems)

    def rows(self) -> list[LabelRow]:
        self.refresh()
        return list(self._file.rows)

    def labels(self, annotator: str) -> dict[str, LabelRow]:
        """``frame_id -> row`` in force for one annotator."""
        self.refresh()
        return dict(self._live.get(annotator, {}))

    def counts(self, frame_ids: Iterable[str] | None = None) -> dict[str, int]:
        """Labelled frames per annotator (only frames in ``frame_ids`` when given)."""
        self.refresh()
        keep = None if frame_ids is None else set(frame_ids)
        return {
            a: sum(1 for f in labels if keep is None or f in keep)
            for a, labels in sorted(self._live.items())
        }

    def append(self, rows: Sequence[LabelRow]) -> None:
        """Append rows to the file (each write is atomic, see the module docstring)."""
        with self._lock:
            self._refresh_locked()
            before = self._sig
            st = append_labels(self.path, rows)
            n_before = self._file.lines
            grew_only_by_us = before is not None and st.st_size == before[1] + len(_encode(rows))
            if grew_only_by_us:
                placed = [replace(r, line=n_before + i) for i, r in enumerate(rows, start=1)]
                self._file.rows.extend(placed)
                self._file.lines += len(rows)
                self._live = by_annotator(self._file.rows)
                self._sig = self._signature(st)
            else:
                self._sig = None
                self._refresh_locked()

    def label(
        self, frame_id: str, yaw_class: int, pitch_class: int, annotator: str, source: str = "human"
    ) -> LabelRow:
        """Validate and append one label."""
        row = make_label(frame_id, yaw_class, pitch_class, source, annotator)
        self.append([row])
        return row

    def undo(self, annotator: str) -> LabelRow:
        """Retract the annotator's most recently written label in force; returns that label."""
        check_annotator(annotator)
        live = self.labels(annotator)
        if not live:
            raise UivnavError(f"annotator {annotator!r} has no label to undo")
        last = max(live.values(), key=lambda r: r.line)
        self.append([make_retraction(last.frame_id, annotator)])
        return last
