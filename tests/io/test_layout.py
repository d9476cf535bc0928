"""Frame ids and file names: no id, however odd, names a file outside the dataset folder; an
IR folder's stamp says which frames it holds."""

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from uivnav.errors import UivnavError
from uivnav.io.layout import (
    check_frame_id,
    frame_file_name,
    frame_path,
    ir_folder_problem,
    read_ir_stamp,
    write_ir_stamp,
)


def test_names():
    assert frame_file_name(12) == frame_file_name("12") == "000012.png"
    assert frame_file_name("s0_f001") == "s0_f001.png"
    for bad in ("../../outside/secret", "", "a/b", ".hidden", "a\nb", "x" * 129, None):
        with pytest.raises(UivnavError, match="is not valid"):
            check_frame_id(bad)


@settings(max_examples=300, deadline=None)
@given(
    fid=st.one_of(
        st.text(max_size=40),
        st.text("./\\abc01", max_size=12),
        st.sampled_from(["..", "../x", "/etc/passwd", "a/../../b", "~", "\x00"]),
    ),
    kind=st.sampled_from(["rgb", "depth", "seg", "ir", "ir_nets"]),
)
def test_any_id_stays_inside(tmp_path_factory, fid, kind):
    root = tmp_path_factory.getbasetemp() / "ds"
    try:
        path = frame_path(root, kind, fid)
    except UivnavError as exc:
        assert "\n" not in str(exc)
        event("refused")
        return
    event("accepted")
    assert path.parent == root / kind and path.resolve().parent == (root / kind).resolve()


def test_ir_stamp_names_the_frames_it_was_made_for(tmp_path):
    ir = tmp_path / "ir"
    ir.mkdir()
    for name in ("000000.png", "000001.png", "s0_f002.png"):
        (ir / name).write_bytes(b"png")
    assert ir_folder_problem(ir, [0, 1]) == f"{ir} has no stamp.json: not a finished `uivnav ir`"
    write_ir_stamp(ir, [0, 1, 1], {"source": "ground-truth", "cmap": "plasma"})
    assert read_ir_stamp(ir)["made_by"] == {"source": "ground-truth", "cmap": "plasma"}
    assert read_ir_stamp(ir)["frames"] == 2
    assert ir_folder_problem(ir, ["0", "1"]) is None  # ids as frames.csv spells them
    assert ir_folder_problem(ir, ["0", "1", "s0_f002"]) == (
        f"{ir} holds the IR of 2 frames, frames.csv has 3"
    )
    assert ir_folder_problem(ir, ["0", "s0_f002"]) == (
        f"{ir} holds the IR of other frames than frames.csv lists"
    )
    assert ir_folder_problem(ir, ["1", "0"]) is not None  # another order: other frames
    (ir / "000001.png").unlink()
    assert ir_folder_problem(ir, ["0", "1"]) == f"{ir} lacks 000001.png"
    assert not list(ir.glob(".*"))  # written atomically: no temporary file left


@pytest.mark.parametrize(
    "text, message",
    [
        ("{", "cannot read"),
        ('{"kind": "uivnav-ir", "frames": "2", "frames_sha256": "x"}', "not an IR folder's stamp"),
        ("[]", "not an IR folder's stamp"),
    ],
)
def test_malformed_ir_stamp_is_one_line(tmp_path, text, message):
    (tmp_path / "stamp.json").write_text(text)
    with pytest.raises(UivnavError, match=message) as exc:
        read_ir_stamp(tmp_path)
    assert "\n" not in str(exc.value)
    assert message in ir_folder_problem(tmp_path, ["0"])
