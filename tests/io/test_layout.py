"""Frame ids and file names: no id, however odd, names a file outside the dataset folder."""

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from uivnav.errors import UivnavError
from uivnav.io.layout import check_frame_id, frame_file_name, frame_path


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
