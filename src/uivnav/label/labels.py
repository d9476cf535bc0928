"""The label file ``labels.csv`` of a dataset folder: append-only, crash-safe, multi-annotator.

Columns (DESIGN.md): ``frame_id, yaw_class, pitch_class, source, annotator, time``. ``source`` is
``human`` (the GUI) or ``expert`` (``uivnav autolabel``); ``time`` is ISO 8601 UTC.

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
import fcntl
import io
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from uivnav.actions import CENTER_CLASS, N_CLASSES
from uivnav.errors import UivnavError

LABELS_FILE = "labels.csv"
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


def check_frame_id(frame_id: str) -> str:
    if not isinstance(frame_id, str) or not frame_id or any(c in frame_id for c in "\r\n"):
        raise UivnavError(f"frame id {frame_id!r} must be a non-empty single-line string")
    return frame_id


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
    if not frame_id:
        raise ValueError("empty frame_id")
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
    path = Path(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    except OSError as exc:
        raise UivnavError(f"cannot write {str(path)!r} ({exc.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        size = os.fstat(fd).st_size
        prefix = b""
        if size == 0:
            prefix = (_HEADER + "\n").encode()
        else:
            with open(path, "rb") as f:
                f.seek(size - 1)
                if f.read(1) != b"\n":
                    prefix = b"\n"
        payload = prefix + _encode(rows)
        written = 0
        while written < len(payload):
            written += os.write(fd, payload[written:])
        os.fsync(fd)
        return os.fstat(fd)
    except OSError as exc:
        raise UivnavError(f"cannot write {str(path)!r} ({exc.strerror})") from None
    finally:
        os.close(fd)  # closing releases the lock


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

    One row per annotator and frame (all annotators unless ``annotator`` is given). Problems in
    the file are ignored here; ``uivnav labels stats`` reports them.
    """
    import pandas as pd

    rows = read_labels(Path(root) / LABELS_FILE).rows
    live = sorted(live_labels(rows).values(), key=lambda r: r.line)
    if annotator is not None:
        live = [r for r in live if r.annotator == annotator]
    df = pd.DataFrame([r.fields() for r in live], columns=list(COLUMNS))
    return df.astype({"yaw_class": "int64", "pitch_class": "int64", "frame_id": str})


class LabelStore:
    """A dataset's labels.csv kept in memory, re-read whenever another process has written it.

    Safe for several threads (one lock) and several processes (``flock`` on every append).
    """

    def __init__(self, path: str | Path) -> None:
        import threading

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


# --- agreement --------------------------------------------------------------------------------


def cohen_kappa(a: np.ndarray, b: np.ndarray, n_classes: int = N_CLASSES) -> float:
    """Cohen's κ of two label vectors; 1.0 when both raters use one and the same class only."""
    a, b = np.asarray(a, int), np.asarray(b, int)
    if a.size == 0:
        return float("nan")
    po = float(np.mean(a == b))
    pa = np.bincount(a, minlength=n_classes) / a.size
    pb = np.bincount(b, minlength=n_classes) / b.size
    pe = float(np.dot(pa, pb))
    return 1.0 if pe >= 1.0 else (po - pe) / (1.0 - pe)


def agreement(first: dict[str, LabelRow], second: dict[str, LabelRow]) -> dict:
    """Agreement of two annotators' labels on the frames both labelled."""
    common = sorted(set(first) & set(second))
    out: dict = {"frames": len(common)}
    if not common:
        return out
    ya = np.array([first[f].yaw_class for f in common])
    yb = np.array([second[f].yaw_class for f in common])
    pa = np.array([first[f].pitch_class for f in common])
    pb = np.array([second[f].pitch_class for f in common])
    yaw_d, pitch_d = np.abs(ya - yb), np.abs(pa - pb)
    out.update(
        yaw_exact=float(np.mean(yaw_d == 0)),
        pitch_exact=float(np.mean(pitch_d == 0)),
        both_exact=float(np.mean((yaw_d == 0) & (pitch_d == 0))),
        yaw_within1=float(np.mean(yaw_d <= 1)),
        pitch_within1=float(np.mean(pitch_d <= 1)),
        both_within1=float(np.mean((yaw_d <= 1) & (pitch_d <= 1))),
        yaw_kappa=cohen_kappa(ya, yb),
        pitch_kappa=cohen_kappa(pa, pb),
    )
    return out


def labels_stats(root: str | Path, annotators: Sequence[str] | None = None) -> dict:
    """Counts per annotator, class histograms, file problems and pairwise agreement."""
    root = Path(root)
    if not root.is_dir():
        raise UivnavError(f"dataset folder {str(root)!r} does not exist")
    path = root / LABELS_FILE
    if not path.is_file():
        raise UivnavError(f"dataset {str(root)!r} has no {LABELS_FILE} yet")
    lf = read_labels(path)
    live = by_annotator(lf.rows)
    names = sorted(live)
    if annotators:
        unknown = [a for a in annotators if a not in live]
        if unknown:
            raise UivnavError(
                f"annotator(s) {', '.join(unknown)} have no labels in {str(path)!r}; "
                f"annotators there: {', '.join(names) or 'none'}"
            )
        names = list(annotators)
    per = {}
    for name in names:
        rows = live[name].values()
        per[name] = {
            "labelled": len(live[name]),
            "sources": sorted({r.source for r in rows}),
            "yaw_hist": np.bincount([r.yaw_class for r in rows], minlength=N_CLASSES).tolist(),
            "pitch_hist": np.bincount([r.pitch_class for r in rows], minlength=N_CLASSES).tolist(),
            "straight_share": float(np.mean([r.yaw_class == CENTER_CLASS for r in rows])),
        }
    pairs = [
        {"a": a, "b": b, **agreement(live[a], live[b])}
        for i, a in enumerate(names)
        for b in names[i + 1 :]
    ]
    return {
        "file": str(path),
        "rows": len(lf.rows),
        "retractions": sum(r.is_retraction for r in lf.rows),
        "problems": lf.problems,
        "annotators": per,
        "agreement": pairs,
    }


def format_stats(stats: dict) -> str:
    """A plain-text report of :func:`labels_stats`."""
    lines = [
        f"{stats['file']}: {stats['rows']} rows ({stats['retractions']} undo), "
        f"{len(stats['problems'])} unreadable line(s)"
    ]
    lines += [f"  ! {p}" for p in stats["problems"][:20]]
    if len(stats["problems"]) > 20:
        lines.append(f"  ! … {len(stats['problems']) - 20} more")
    lines.append(f"{'annotator':<20} {'labelled':>8}  yaw histogram (0..6)      pitch histogram")
    for name, s in stats["annotators"].items():
        lines.append(
            f"{name:<20} {s['labelled']:>8}  {' '.join(f'{v:>3}' for v in s['yaw_hist'])}  "
            f"{' '.join(f'{v:>3}' for v in s['pitch_hist'])}"
        )
    for p in stats["agreement"]:
        if not p["frames"]:
            lines.append(f"{p['a']} vs {p['b']}: no frames labelled by both")
            continue
        lines.append(
            f"{p['a']} vs {p['b']} on {p['frames']} frames: exact yaw {p['yaw_exact']:.1%} "
            f"pitch {p['pitch_exact']:.1%} both {p['both_exact']:.1%}; within ±1 yaw "
            f"{p['yaw_within1']:.1%} pitch {p['pitch_within1']:.1%} both {p['both_within1']:.1%}; "
            f"Cohen's kappa yaw {p['yaw_kappa']:.3f} pitch {p['pitch_kappa']:.3f}"
        )
    return "\n".join(lines)
