import json
import multiprocessing as mp

import numpy as np
import pandas as pd
import pytest

from uivnav.cli import main
from uivnav.errors import UivnavError
from uivnav.label.labels import (
    COLUMNS,
    LABELS_FILE,
    LabelStore,
    agreement,
    append_labels,
    by_annotator,
    cohen_kappa,
    label_table,
    labels_stats,
    make_label,
    read_labels,
)


def _rows(file):
    return [(r.frame_id, r.yaw_class, r.pitch_class, r.source, r.annotator) for r in file.rows]


def test_append_and_read_round_trip_is_pandas_readable(tmp_path):
    path = tmp_path / LABELS_FILE
    append_labels(path, [make_label("a", 0, 6, "human", "alice")])
    append_labels(path, [make_label("b", 3, 3, "expert", "expert")])
    lf = read_labels(path)
    assert lf.problems == []
    assert _rows(lf) == [("a", 0, 6, "human", "alice"), ("b", 3, 3, "expert", "expert")]
    assert [r.line for r in lf.rows] == [2, 3]
    df = pd.read_csv(path, dtype={"frame_id": str})
    assert tuple(df.columns) == COLUMNS
    assert df["yaw_class"].tolist() == [0, 3]


@pytest.mark.parametrize("bad", [7, -1, 3.0, "3", True])
def test_out_of_range_or_non_integer_class_is_refused(tmp_path, bad):
    with pytest.raises(UivnavError, match="class"):
        make_label("a", bad, 3, "human", "alice")
    store = LabelStore(tmp_path / LABELS_FILE)
    with pytest.raises(UivnavError, match="pitch class"):
        store.label("a", 3, bad, "alice")
    assert not (tmp_path / LABELS_FILE).exists()


def test_bad_source_and_annotator_are_refused():
    with pytest.raises(UivnavError, match="source"):
        make_label("a", 3, 3, "robot", "alice")
    with pytest.raises(UivnavError, match="annotator"):
        make_label("a", 3, 3, "human", "al,ice")


def test_torn_last_line_is_reported_and_the_next_append_stays_intact(tmp_path):
    path = tmp_path / LABELS_FILE
    append_labels(path, [make_label("a", 1, 2, "human", "alice")])
    with path.open("ab") as f:
        f.write(b"b,4,")  # a crash mid-write
    lf = read_labels(path)
    assert _rows(lf) == [("a", 1, 2, "human", "alice")]
    assert lf.problems == ["line 3: truncated (no line end), ignored"]
    append_labels(path, [make_label("c", 5, 3, "human", "alice")])
    lf = read_labels(path)
    assert _rows(lf) == [("a", 1, 2, "human", "alice"), ("c", 5, 3, "human", "alice")]
    assert len(lf.problems) == 1 and lf.problems[0].startswith("line 3: 3 fields")


def test_malformed_lines_are_reported_by_number_and_the_rest_kept(tmp_path):
    path = tmp_path / LABELS_FILE
    good = "x,3,3,human,alice,2025-01-01T00:00:00+00:00"
    path.write_bytes(
        b"frame_id,yaw_class,pitch_class,source,annotator,time\n"
        + good.encode()
        + b"\n"
        + b"y,9,3,human,alice,2025-01-01T00:00:00+00:00\n"  # out of range
        + b"z,3,3,human,alice,yesterday\n"  # bad time
        + b"w,3,3,robot,alice,2025-01-01T00:00:00+00:00\n"  # bad source
        + b"\xff\xfe,3,3\n"  # not UTF-8
        + b"v,,,undo,alice,2025-01-01T00:00:01+00:00\n"
    )
    lf = read_labels(path)
    assert [r.frame_id for r in lf.rows] == ["x", "v"]
    assert [p.split(":")[0] for p in lf.problems] == ["line 3", "line 4", "line 5", "line 6"]
    assert "yaw_class '9'" in lf.problems[0]


def test_headerless_file_keeps_its_rows(tmp_path):
    path = tmp_path / LABELS_FILE
    path.write_text("x,3,3,human,alice,2025-01-01T00:00:00+00:00\n")
    lf = read_labels(path)
    assert [r.frame_id for r in lf.rows] == ["x"]
    assert lf.problems == []  # a headerless first row that parses is simply kept


def test_undo_retracts_latest_label_and_history_stays(tmp_path):
    store = LabelStore(tmp_path / LABELS_FILE)
    store.label("a", 1, 3, "alice")
    store.label("b", 2, 3, "alice")
    store.label("a", 5, 3, "alice")  # relabel: latest wins
    assert {f: r.yaw_class for f, r in store.labels("alice").items()} == {"a": 5, "b": 2}
    undone = store.undo("alice")  # the most recently written label in force
    assert (undone.frame_id, undone.yaw_class) == ("a", 5)
    assert set(store.labels("alice")) == {"b"}
    assert store.undo("alice").frame_id == "b"
    with pytest.raises(UivnavError, match="no label to undo"):
        store.undo("alice")
    lf = read_labels(tmp_path / LABELS_FILE)
    assert [r.source for r in lf.rows] == ["human"] * 3 + ["undo"] * 2


def test_two_annotators_are_both_kept(tmp_path):
    store = LabelStore(tmp_path / LABELS_FILE)
    store.label("a", 1, 3, "alice")
    store.label("a", 2, 3, "bob")
    store.undo("bob")
    store.label("b", 4, 4, "bob")
    assert store.counts() == {"alice": 1, "bob": 1}
    assert store.counts(["a"]) == {"alice": 1, "bob": 0}
    table = label_table(tmp_path)
    assert table[["frame_id", "annotator", "yaw_class"]].values.tolist() == [
        ["a", "alice", 1],
        ["b", "bob", 4],
    ]
    assert table["yaw_class"].dtype == np.int64
    assert label_table(tmp_path, "bob")["frame_id"].tolist() == ["b"]


def test_store_sees_rows_written_by_another_writer(tmp_path):
    one, two = LabelStore(tmp_path / LABELS_FILE), LabelStore(tmp_path / LABELS_FILE)
    one.label("a", 1, 3, "alice")
    two.label("b", 2, 3, "bob")
    one.label("c", 3, 3, "alice")
    assert one.counts() == two.counts() == {"alice": 2, "bob": 1}
    assert [r.line for r in one.rows()] == [2, 3, 4]


def _writer(path, name, n):
    store = LabelStore(path)
    for i in range(n):
        store.label(f"{name}{i}", i % 7, 3, name)


def test_concurrent_processes_never_lose_or_tear_rows(tmp_path):
    path = tmp_path / LABELS_FILE
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(path, n, 40)) for n in ("p", "q")]
    for p in procs:
        p.start()
    for p in procs:
        p.join(20)
    lf = read_labels(path)
    assert lf.problems == []
    assert {a: len(v) for a, v in by_annotator(lf.rows).items()} == {"p": 40, "q": 40}
    assert path.read_text().count("frame_id") == 1  # one header


def test_cohen_kappa_and_agreement():
    assert cohen_kappa([0, 1, 2, 0], [0, 1, 1, 0]) == pytest.approx(0.6)
    assert cohen_kappa([3, 3], [3, 3]) == 1.0
    mk = lambda y, p: make_label("f", y, p, "human", "a")  # noqa: E731
    a = {"1": mk(3, 3), "2": mk(2, 3), "3": mk(0, 6), "4": mk(6, 6)}
    b = {"1": mk(3, 3), "2": mk(3, 3), "3": mk(4, 6), "9": mk(1, 1)}
    ag = agreement(a, b)
    assert ag["frames"] == 3
    assert ag["yaw_exact"] == pytest.approx(1 / 3)
    assert ag["yaw_within1"] == pytest.approx(2 / 3)
    assert ag["pitch_exact"] == 1.0 and ag["both_exact"] == pytest.approx(1 / 3)
    assert agreement(a, {}) == {"frames": 0}


def test_labels_stats_cli(tmp_path, dataset, capsys):
    store = LabelStore(dataset / LABELS_FILE)
    for fid, (ya, yb) in {"s0_f000": (3, 3), "s0_f001": (2, 3), "s0_f002": (5, 5)}.items():
        store.label(fid, ya, 3, "alice")
        store.label(fid, yb, 3, "bob")
    with (dataset / LABELS_FILE).open("a") as f:
        f.write("garbage line\n")
    out = tmp_path / "stats.json"
    assert main(["labels", "stats", str(dataset), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "alice vs bob on 3 frames: exact yaw 66.7%" in text
    assert "line 8" in text
    stats = json.loads(out.read_text())
    assert stats["agreement"][0]["yaw_within1"] == 1.0
    assert stats["annotators"]["alice"]["yaw_hist"] == [0, 0, 1, 1, 0, 1, 0]
    assert labels_stats(dataset, ["bob"])["agreement"] == []


def test_labels_stats_errors(tmp_path, dataset, capsys):
    assert main(["labels", "stats", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["labels", "stats", str(dataset)]) == 2
    assert "no labels.csv" in capsys.readouterr().err
    LabelStore(dataset / LABELS_FILE).label("s0_f000", 3, 3, "alice")
    assert main(["labels", "stats", str(dataset), "--annotators", "alice,carol"]) == 2
    assert "carol" in capsys.readouterr().err
