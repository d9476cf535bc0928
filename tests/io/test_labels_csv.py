"""labels.csv: fuzzed files never crash the reader; appended histories give the labels in force."""

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from uivnav.io.labels import (
    LABELS_FILE,
    append_labels,
    label_table,
    make_label,
    make_retraction,
    parse_labels,
    read_labels,
)
from uivnav.io.layout import frame_id_problem

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
GOOD = "7,3,4,human,alice,2026-01-01T00:00:00+00:00"
FIELD = st.one_of(
    st.sampled_from(["", "3", "9", "-1", "x", "human", "expert", "undo", "alice", "../a", "a b"]),
    st.sampled_from(["2026-01-01T00:00:00+00:00", "yesterday"]),
    st.text(max_size=6),
)


@FUZZ
@given(
    lines=st.lists(
        st.one_of(st.just(GOOD), st.lists(FIELD, max_size=7).map(",".join), st.binary(max_size=20)),
        max_size=8,
    ),
    header=st.booleans(),
    torn=st.binary(max_size=10),
)
def test_fuzzed_label_files_parse_without_exceptions(lines, header, torn):
    """Any bytes: rows that are valid labels or retractions, every other line one problem."""
    parts = [("frame_id,yaw_class,pitch_class,source,annotator,time" if header else "")]
    parts += [x.decode("latin-1") if isinstance(x, bytes) else x for x in lines]
    data = "\n".join(parts).encode("utf-8", "surrogateescape") + b"\n" + torn
    out = parse_labels(data)
    event("valid rows" if out.rows else "no valid row")
    assert all("\n" not in p for p in out.problems)
    for row in out.rows:
        assert frame_id_problem(row.frame_id) is None
        if row.is_retraction:
            assert row.yaw_class is None and row.pitch_class is None
        else:
            assert 0 <= row.yaw_class <= 6 and 0 <= row.pitch_class <= 6


OP = st.tuples(
    st.sampled_from(["alice", "bob", "expert"]),
    st.sampled_from(["1", "2", "s0_f3"]),
    st.one_of(st.none(), st.tuples(st.integers(0, 6), st.integers(0, 6))),  # None: undo
)


@settings(FUZZ, max_examples=60)  # every append is fsync'd
@given(batches=st.lists(st.lists(OP, min_size=1, max_size=4), max_size=4), crash=st.booleans())
def test_appended_history_gives_the_labels_in_force(tmp_path_factory, batches, crash):
    """Per annotator and frame the latest row wins; a retraction withdraws; a crash's torn line
    is reported and does not hide the next rows."""
    root = tmp_path_factory.mktemp("labels")
    model: dict[tuple[str, str], tuple[int, int]] = {}
    for i, batch in enumerate(batches):
        rows = []
        for who, fid, classes in batch:
            source = "expert" if who == "expert" else "human"
            if classes is None:
                rows.append(make_retraction(fid, who))
                model.pop((who, fid), None)
            else:
                rows.append(make_label(fid, *classes, source, who))
                model[(who, fid)] = classes
        append_labels(root / LABELS_FILE, rows)
        if crash and i == 0:
            with open(root / LABELS_FILE, "ab") as f:
                f.write(b"9,1,1,human,al")  # torn
    table = label_table(root)
    got = {(r.annotator, r.frame_id): (r.yaw_class, r.pitch_class) for r in table.itertuples()}
    assert got == model
    problems = read_labels(root / LABELS_FILE).problems
    assert len(problems) == (1 if crash and batches else 0)
