"""``frames.csv``: one row per frame of a dataset folder (docs/design.md), read validated and
appended crash-safe.

Columns as ``uivnav dataset`` writes them: :data:`COLUMNS` (id, world, seeds, pose, altitude,
water parameters, image size, depth range); other tools may write fewer (``frame_id`` is the only
one always required; a reader names the others it needs). Every value is checked on reading: a
missing column, a bad or repeated frame id, a non-integer seed or size, a non-numeric or
non-finite pose is a one-line UivnavError naming the file, and the row and column. Rows are
appended under a lock in one write, never with a frame id the file already has; a crash can
leave only a torn last line, which readers skip and the next append cuts off.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError
from uivnav.files import append_locked
from uivnav.io.labels import read_labels
from uivnav.io.layout import FRAMES_CSV, LABELS_FILE, frame_id_problem

POSE_COLUMNS = ["x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "altitude_m"]
WATER_FIELDS = ("beta_d", "beta_b", "b_inf", "k_d")
WATER_COLUMNS = ["water"] + [f"water_{f}_{c}" for f in WATER_FIELDS for c in "rgb"]
COLUMNS = [
    "frame_id",
    "world",
    "site_index",
    "ooi",
    "site_seed",
    "seed",
    *POSE_COLUMNS,
    *WATER_COLUMNS,
    "width",
    "height",
    "max_range_m",
]
INT_COLUMNS = ("site_index", "site_seed", "seed")
SIZE_COLUMNS = ("width", "height")  # positive integers (pixels)
FLOAT_COLUMNS = (*POSE_COLUMNS, *WATER_COLUMNS[1:], "max_range_m")  # finite; may be empty
DR_PREFIX = "dr_"  # optional domain-randomization parameters (finite numbers), after COLUMNS
NEAR_COLUMN = "near_obstacle"  # optional, 0/1: the pose was moved to face an obstacle
IMAGE_COLUMNS = ("world", "width", "height")  # what reading a frame's images needs
MAX_SIZE_PX = 65535
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def frames_path(root: str | Path) -> Path:
    """``root/frames.csv``, after checking that ``root`` is a dataset folder."""
    root = Path(root)
    if not root.is_dir():
        raise UivnavError(f"dataset folder {str(root)!r} does not exist")
    path = root / FRAMES_CSV
    if not path.is_file():
        raise UivnavError(
            f"{root} is not a dataset folder (no {FRAMES_CSV}; make one with `uivnav dataset`)"
        )
    return path


def _bad(path: Path, row: int, col: str, value: str, what: str) -> UivnavError:
    return UivnavError(f"{path} row {row + 1}, column {col}: {value!r} is not {what}")


def _integers(path: Path, col: str, values, positive: bool = False) -> np.ndarray:
    text = values.str.strip()
    ok = text.str.fullmatch(r"[+-]?\d{1,19}").to_numpy(bool, copy=True)
    big = [int(v) for v in text[ok]]
    ok[ok] = [INT64_MIN <= v <= INT64_MAX for v in big]
    out = np.zeros(len(text), np.int64)
    out[ok] = [v for v in big if INT64_MIN <= v <= INT64_MAX]
    if positive:
        ok &= (out >= 1) & (out <= MAX_SIZE_PX)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        what = f"an integer in 1..{MAX_SIZE_PX}" if positive else "an integer"
        raise _bad(path, i, col, values.iloc[i], what)
    return out


def _floats(path: Path, col: str, values, positive: bool = False) -> np.ndarray:
    import pandas as pd

    text = values.str.strip()
    out = pd.to_numeric(text.where(text != ""), errors="coerce").to_numpy(np.float64)
    ok = np.isfinite(out) | (text == "").to_numpy(bool, copy=True)
    if positive:
        ok &= ~(out <= 0)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        what = "a positive number" if positive else "a finite number"
        raise _bad(path, i, col, values.iloc[i], what)
    return out


def read_frames(root: str | Path, integer_ids: bool = False, need: Sequence[str] = ()):
    """``frames.csv`` of a dataset folder as a validated pandas DataFrame, file order.

    ``frame_id`` is a str column (``int64`` with ``integer_ids``, which then requires all-digit
    ids), one row a frame; seeds, indices and sizes are ``int64``; pose, water and range columns
    ``float64`` (NaN where empty); the rest str. ``need``: the columns the caller reads besides
    ``frame_id`` (e.g. :data:`IMAGE_COLUMNS`). A torn last line is skipped.
    """
    import pandas as pd

    path = frames_path(root)
    try:
        data = path.read_bytes()
        text = data[: data.rfind(b"\n") + 1].decode("utf-8")
    except OSError as exc:
        raise UivnavError(f"cannot read {path} ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise UivnavError(f"{path} is not UTF-8 text") from None
    try:
        lines = [r for r in csv.reader(io.StringIO(text, newline="")) if r]
    except csv.Error as exc:
        raise UivnavError(f"{path} is not a valid frames table ({exc})") from None
    if not lines:
        raise UivnavError(f"{path} is empty (no header line)")
    header, rows = lines[0], lines[1:]
    missing = [c for c in dict.fromkeys(("frame_id", *need)) if c not in header]
    if missing:
        plural = "s" if len(missing) > 1 else ""
        raise UivnavError(f"{path} has no {', '.join(missing)} column{plural}")
    if len(set(header)) != len(header):
        raise UivnavError(f"{path} repeats a column name in its header {header}")
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise UivnavError(f"{path} row {i + 1} has {len(row)} fields, the header {len(header)}")
    return _typed(path, pd.DataFrame(rows or None, columns=header, dtype=str), integer_ids)


def _frame_key(fid: str):
    """What names a frame's images: ``7``, ``07`` and ``000007`` are one frame."""
    return int(fid) if fid.isascii() and fid.isdigit() else fid


def _repeated(path: Path, ids: Sequence[str]) -> UivnavError | None:
    """The error for the first frame of ``ids`` (rows 1, 2, …) listed twice, or None."""
    rows: dict = {}
    for i, fid in enumerate(ids):
        rows.setdefault(_frame_key(fid), []).append(i + 1)
    first = min((r for r in rows.values() if len(r) > 1), key=lambda r: r[1], default=None)
    if first is None:
        return None
    spelled = list(dict.fromkeys(ids[r - 1] for r in first))
    also = f" (as {', '.join(map(repr, spelled))})" if len(spelled) > 1 else ""
    times = "twice" if len(first) == 2 else f"{len(first)} times"
    numbers = ", ".join(map(str, first[:-1])) + f" and {first[-1]}"
    return UivnavError(
        f"{path} rows {numbers}, column frame_id: frame {spelled[0]!r} is listed {times}{also}; "
        "a frame has one row"
    )


def _typed(path: Path, df, integer_ids: bool):
    """The str table ``df`` with its values checked and typed (see :func:`read_frames`)."""
    ids = df["frame_id"]
    for i, fid in enumerate(ids):
        problem = frame_id_problem(fid)
        if problem or (integer_ids and not fid.isdigit()):
            raise _bad(path, i, "frame_id", fid, "a valid frame id" if problem else "an integer")
    repeated = _repeated(path, list(ids))
    if repeated:
        raise repeated
    if integer_ids:
        df["frame_id"] = _integers(path, "frame_id", ids)
    for col in INT_COLUMNS + SIZE_COLUMNS:
        if col in df.columns:
            df[col] = _integers(path, col, df[col], positive=col in SIZE_COLUMNS)
    if NEAR_COLUMN in df.columns:
        near = _integers(path, NEAR_COLUMN, df[NEAR_COLUMN])
        bad = np.flatnonzero((near != 0) & (near != 1))
        if len(bad):
            raise _bad(path, int(bad[0]), NEAR_COLUMN, df[NEAR_COLUMN].iloc[bad[0]], "0 or 1")
        df[NEAR_COLUMN] = near
    for col in FLOAT_COLUMNS:
        if col in df.columns:
            df[col] = _floats(path, col, df[col], positive=col == "max_range_m")
    for col in df.columns:
        if col.startswith(DR_PREFIX):
            df[col] = _floats(path, col, df[col])
    return df


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        if not math.isfinite(v):
            raise UivnavError(f"value {v!r} cannot be written to {FRAMES_CSV}")
        return f"{v:.6g}"
    text = str(v)
    if any(ch in text for ch in ',"\r\n'):
        raise UivnavError(f"value {text!r} cannot be written to {FRAMES_CSV}")
    return text


def append_frames(root: str | Path, rows: Sequence[dict]) -> None:
    """Append rows to ``root/frames.csv`` in one locked write, under the file's own header
    (:data:`COLUMNS` for a new file). Missing values stay empty where the reader allows it;
    rows the reader would refuse are a UivnavError. A torn last line is cut off."""
    path = Path(root) / FRAMES_CSV

    import pandas as pd

    def cells(first: bytes) -> tuple[list[str], list[list[str]]]:
        if first:
            header = first.decode("utf-8", "replace").split(",")
        else:  # a new file: COLUMNS, near_obstacle if given, the dr_* columns in first-seen order
            near = [NEAR_COLUMN] if any(NEAR_COLUMN in r for r in rows) else []
            extra = [k for r in rows for k in r if k.startswith(DR_PREFIX)]
            header = list(COLUMNS) + near + list(dict.fromkeys(extra))
        if "frame_id" not in header:
            raise UivnavError(f"{path} has no frame_id column; use a new dataset folder")
        out = [[_csv_value(r.get(c)) for c in header] for r in rows]
        try:  # what the reader would refuse is never written
            _typed(path, pd.DataFrame(out, columns=header, dtype=str), integer_ids=False)
        except UivnavError as exc:
            raise UivnavError(f"cannot append to {exc}") from None
        return header, out

    def encode(first: bytes) -> bytes:  # under the lock: the file's rows are final
        header, out = checked if first == seen else cells(first)
        if first:
            _refuse_listed(path, header, [c[header.index("frame_id")] for c in out])
        lines = [] if first else [",".join(header)]
        return ("\n".join(lines + [",".join(c) for c in out]) + "\n").encode("utf-8")

    seen = b""
    if path.is_file():
        with open(path, "rb") as f:
            head = f.read(1 << 16)
        seen = head.split(b"\n")[0].rstrip(b"\r") if b"\n" in head else b""
    checked = cells(seen)  # before the file is opened: a refused row creates nothing
    if rows:
        append_locked(path, encode, drop_torn=True)


def _refuse_listed(path: Path, header: list[str], new: list[str]) -> None:
    """A UivnavError when ``path`` already lists a frame of ``new`` (two writers that took the
    same next id, or a rerun appending what it wrote before)."""
    col = header.index("frame_id")
    with open(path, "rb") as f:
        data = f.read()
    text = data.decode("utf-8", "replace")
    if b'"' in data:  # quoted cells: parse them as the reader does
        try:
            cells = [r for r in csv.reader(io.StringIO(text, newline="")) if r][1:]
        except csv.Error as exc:
            raise UivnavError(f"{path} is not a valid frames table ({exc})") from None
    else:  # as uivnav writes it: no quotes, the id is the col-th cell
        lines = (line.rstrip("\r") for line in text.split("\n")[1:])
        cells = [line.split(",", col + 1) for line in lines if line]
    wanted = {_frame_key(fid): fid for fid in new}
    for row, values in enumerate(cells, 1):
        if len(values) > col and _frame_key(values[col]) in wanted:
            fid = wanted[_frame_key(values[col])]
            raise UivnavError(
                f"cannot append frame {fid!r} to {path}: row {row} lists it already; a frame has "
                "one row"
            )


def next_frame_id(root: str | Path) -> int:
    """One past the largest all-digit frame id in frames.csv and labels.csv (0 for none)."""
    root = Path(root)
    ids = [int(r.frame_id) for r in read_labels(root / LABELS_FILE).rows if r.frame_id.isdigit()]
    if (root / FRAMES_CSV).is_file():
        ids += [int(v) for v in read_frames(root)["frame_id"] if v.isdigit()]
    return max(ids, default=-1) + 1
