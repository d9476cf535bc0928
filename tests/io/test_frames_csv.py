"""frames.csv: errors naming file, row and column; missing columns and repeated frames refused;
crash-safe appends; fuzzed tables."""

import math

import numpy as np
import pytest
from fuzzcheck import outcome
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from uivnav.errors import UivnavError
from uivnav.io.frames import (
    COLUMNS,
    IMAGE_COLUMNS,
    append_frames,
    next_frame_id,
    read_frames,
)
from uivnav.io.labels import append_labels, make_label

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _table(root, text: str):
    root.mkdir(exist_ok=True)
    (root / "frames.csv").write_text(text)
    return root


@pytest.mark.parametrize(
    ("text", "integer_ids", "message"),
    [
        ("frame_id,width\n0,32\nx1,32\n", True, r"row 2, column frame_id: 'x1' is not an integer"),
        ("frame_id,width\n0,wide\n", False, r"row 1, column width: 'wide' is not an integer"),
        ("frame_id,height\n0,0\n", False, r"column height: '0' is not an integer in 1\.\.65535"),
        ("frame_id,x_m\n0,nan\n", False, r"column x_m: 'nan' is not a finite number"),
        ("frame_id,max_range_m\n0,-3\n", False, r"column max_range_m: '-3' is not a positive"),
        ("frame_id\n../../outside/secret\n", False, r"column frame_id: '\.\./\.\./outside/secret'"),
        ("frame_id,seed\n0,1.5\n", False, r"column seed: '1\.5' is not an integer"),
        ("frame_id,near_obstacle\n0,1\n1,2\n", False, r"row 2, column near_obstacle: '2' is not 0"),
        ("world\nw0\n", False, "has no frame_id column"),
        ("", False, r"is empty"),
        ("frame_id,a\n0,1,2,3\n", False, "row 1 has 4 fields, the header 2"),
    ],
)
def test_bad_tables_name_file_row_and_column(tmp_path, text, integer_ids, message):
    root = _table(tmp_path / "d", text)
    with pytest.raises(UivnavError, match=message) as info:
        read_frames(root, integer_ids=integer_ids)
    assert "\n" not in str(info.value) and "frames.csv" in str(info.value)


def test_missing_columns_are_named_in_one_line(tmp_path):
    root = _table(tmp_path / "d", "frame_id,world\n0,w0\n")
    with pytest.raises(UivnavError, match=r"frames\.csv has no width, height columns$"):
        read_frames(root, need=IMAGE_COLUMNS)
    with pytest.raises(UivnavError, match="has no frame_id, ooi columns"):
        read_frames(_table(tmp_path / "e", "world\nw0\n"), need=("ooi",))
    assert read_frames(root, need=("world",))["world"].tolist() == ["w0"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("frame_id\n1\n2\n2\n1\n", r"rows 2 and 3, column frame_id: frame '2' is listed twice;"),
        ("frame_id\na\nb\na\na\n", r"rows 1, 3 and 4, column frame_id: frame 'a' is listed 3 t"),
        ("frame_id\n7\n007\n", r"rows 1 and 2, .* frame '7' is listed twice \(as '7', '007'\)"),
    ],
)
def test_a_frame_listed_twice_is_refused(tmp_path, text, message):
    """``7`` and ``007`` name the same images (000007.png): one frame."""
    with pytest.raises(UivnavError, match=message):
        read_frames(_table(tmp_path / "d", text))


def test_appends_never_list_a_frame_twice(tmp_path):
    full = {"frame_id": 1, "site_index": 0, "site_seed": 1, "seed": 2, "width": 8, "height": 8}
    append_frames(tmp_path, [full, {**full, "frame_id": 2}])
    before = (tmp_path / "frames.csv").read_bytes()
    with pytest.raises(UivnavError, match=r"cannot append frame '02' .*: row 2 lists it already"):
        append_frames(tmp_path, [{**full, "frame_id": 3}, {**full, "frame_id": "02"}])
    with pytest.raises(UivnavError, match=r"cannot append .* rows 1 and 2, column frame_id"):
        append_frames(tmp_path, [{**full, "frame_id": 5}, {**full, "frame_id": 5}])
    assert (tmp_path / "frames.csv").read_bytes() == before  # nothing of either batch
    append_frames(tmp_path, [{**full, "frame_id": 3}])
    assert read_frames(tmp_path, integer_ids=True)["frame_id"].tolist() == [1, 2, 3]


def test_types_torn_line_and_missing_folder(tmp_path):
    root = _table(tmp_path / "d", "frame_id,world,width,x_m\n7,w0,32,1.5\n8,w1,32,\n9,w2,3")
    df = read_frames(root, integer_ids=True)  # the torn last line is skipped
    assert df["frame_id"].tolist() == [7, 8] and df["width"].dtype == np.int64
    assert df["x_m"].iloc[0] == 1.5 and math.isnan(df["x_m"].iloc[1])
    assert read_frames(root)["frame_id"].tolist() == ["7", "8"]
    with pytest.raises(UivnavError, match="does not exist"):
        read_frames(tmp_path / "nope")
    with pytest.raises(UivnavError, match="not a dataset folder"):
        read_frames(tmp_path)


def test_append_cuts_torn_line_and_keeps_header(tmp_path):
    root = _table(tmp_path / "d", "frame_id,world\n1,w0\n2,w")
    append_frames(root, [{"frame_id": 3, "world": "w1", "x_m": 2.0}])  # x_m: not in this header
    assert (root / "frames.csv").read_text() == "frame_id,world\n1,w0\n3,w1\n"
    new = tmp_path / "n"
    new.mkdir()
    with pytest.raises(UivnavError, match="cannot append to .* column site_index: ''"):
        append_frames(new, [{"frame_id": "a", "x_m": 1 / 3}])
    assert not (new / "frames.csv").exists()
    full = {"frame_id": "a", "site_index": 0, "site_seed": 1, "seed": 2, "width": 8, "height": 8}
    append_frames(new, [{**full, "x_m": 1 / 3}])
    df = read_frames(new)
    assert list(df.columns) == COLUMNS and df["x_m"].iloc[0] == pytest.approx(0.333333)
    with pytest.raises(UivnavError, match="cannot be written"):
        append_frames(new, [{"frame_id": "b", "world": "a,b"}])
    with pytest.raises(UivnavError, match="not a valid frame id"):
        append_frames(new, [{"frame_id": "../b"}])


def test_next_frame_id_counts_frames_and_labels(tmp_path):
    root = _table(tmp_path / "d", "frame_id\n3\ns0_f9\n")
    assert next_frame_id(root) == 4
    append_labels(root / "labels.csv", [make_label("12", 3, 3, "expert", "expert")])
    assert next_frame_id(root) == 13


# --- fuzz ------------------------------------------------------------------------------------

CELLS = {
    "frame_id": st.one_of(
        st.integers(0, 10**6).map(str),
        st.sampled_from(["s0_f001", "", "../x", "a b", "x" * 200, "-1", "1.0"]),
    ),
    "world": st.text("abcw0_", max_size=6),
    "seed": st.one_of(st.integers(-(2**40), 2**40).map(str), st.sampled_from(["", "x", "1e3"])),
    "width": st.one_of(st.integers(-5, 70000).map(str), st.sampled_from(["", "wide", "3.0"])),
    "height": st.one_of(st.integers(1, 200).map(str), st.sampled_from(["0", "-1", " 24"])),
    "x_m": st.one_of(st.floats().map(repr), st.sampled_from(["", "abc", "1e999", "inf"])),
    "max_range_m": st.one_of(st.floats(-1, 100).map(str), st.sampled_from(["", "0", "nan"])),
}


@FUZZ
@given(
    columns=st.lists(st.sampled_from(sorted(CELLS)), min_size=1, max_size=5, unique=True),
    data=st.data(),
    n=st.integers(0, 5),
    torn=st.text(",0123456789abc", max_size=8),
    integer_ids=st.booleans(),
    need=st.lists(st.sampled_from(["world", "width", "height"]), max_size=2),
)
def test_fuzzed_tables_read_or_fail_in_one_line(
    tmp_path_factory, columns, data, n, torn, integer_ids, need
):
    """Any table: a validated DataFrame (each frame once, every column asked for), or a
    one-line error naming file, row and column."""
    rows = [[data.draw(CELLS[c]) for c in columns] for _ in range(n)]
    text = "\n".join([",".join(columns)] + [",".join(r) for r in rows]) + "\n" + torn
    root = _table(tmp_path_factory.mktemp("f") / "d", text)
    try:
        df = read_frames(root, integer_ids=integer_ids, need=need)
    except UivnavError as exc:
        msg = str(exc)
        assert "\n" not in msg and "frames.csv" in msg
        if "frame_id" in columns and rows and "row " in msg:
            assert "column " in msg
        event("one-line error")
        return
    event("valid result")
    assert len(df) <= n and set(need) <= set(df.columns)
    if len(df):
        assert "frame_id" in df.columns
        ids = df["frame_id"].tolist()
        keys = [int(v) if str(v).isdigit() else v for v in ids]
        assert len(set(keys)) == len(keys)
        assert (
            all(isinstance(v, int) for v in ids) if integer_ids else all("/" not in v for v in ids)
        )
        for c in ("width", "height"):
            if c in df.columns:
                assert df[c].between(1, 65535).all()
        if "x_m" in df.columns:
            assert not np.isinf(df["x_m"]).any()


@FUZZ
@given(raw=st.binary(max_size=120))
def test_fuzzed_bytes_read_or_fail_in_one_line(tmp_path_factory, raw):
    root = tmp_path_factory.mktemp("b")
    (root / "frames.csv").write_bytes(b"frame_id,width\n" + raw + b"\n")
    outcome(read_frames, root)


ROW = st.fixed_dictionaries(
    {
        "world": st.text("abcxyz_0123456789", min_size=1, max_size=8),
        "site_index": st.integers(-1, 100),
        "site_seed": st.integers(0, 2**31),
        "seed": st.integers(-(2**62), 2**62),
        "x_m": st.floats(-1e6, 1e6),
        "width": st.integers(1, 4096),
        "height": st.integers(1, 4096),
    }
)


@settings(FUZZ, max_examples=40)  # every append is fsync'd: slow disks make it costly
@given(
    batches=st.lists(st.lists(ROW, max_size=4), max_size=3),
    ids=st.lists(st.integers(0, 10**9), min_size=12, max_size=12, unique=True),
    torn=st.binary(max_size=5),
)
def test_appended_rows_read_back(tmp_path_factory, batches, ids, torn):
    root = tmp_path_factory.mktemp("a")
    batches = [[{**r, "frame_id": ids.pop()} for r in b] for b in batches]
    for i, batch in enumerate(batches):
        append_frames(root, batch)
        if i == 0 and batch and torn and b"\n" not in torn:
            with open(root / "frames.csv", "ab") as f:
                f.write(torn)  # a crash mid-append: the next append cuts it off
    rows = [r for b in batches for r in b]
    if not rows:
        assert not (root / "frames.csv").exists()
        return
    df = read_frames(root, integer_ids=True)
    assert df["frame_id"].tolist() == [r["frame_id"] for r in rows]
    assert df["seed"].tolist() == [r["seed"] for r in rows]
    assert df["world"].tolist() == [r["world"] for r in rows]
    np.testing.assert_allclose(df["x_m"], [r["x_m"] for r in rows], rtol=1e-5, atol=1e-300)
