"""atomic_folder: a folder is built beside its target and appears whole, or not at all."""

import stat

import pytest

from uivnav.errors import UivnavError
from uivnav.files import atomic_folder


def names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_the_finished_folder_moves_into_place(tmp_path):
    out = tmp_path / "deep" / "out"
    with atomic_folder(out) as tmp:
        assert tmp.parent == out.parent and tmp.name.startswith(".out.tmp-")
        (tmp / "a.txt").write_text("a")
        assert not out.exists()  # nothing at out until the block ends
    assert names(out) == ["a.txt"] and names(out.parent) == ["out"]
    assert stat.S_IMODE(out.stat().st_mode) == 0o755  # not mkdtemp's private 0o700


def test_an_empty_folder_is_replaced(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with atomic_folder(out) as tmp:
        (tmp / "a.txt").write_text("a")
    assert names(out) == ["a.txt"] and names(tmp_path) == ["out"]


def test_an_exception_leaves_nothing_behind(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="boom"), atomic_folder(out) as tmp:
        (tmp / "a.txt").write_text("a")
        raise RuntimeError("boom")
    assert names(tmp_path) == []


def test_a_folder_that_is_not_empty_is_kept_unless_replace(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(OSError), atomic_folder(out) as tmp:
        (tmp / "new.txt").write_text("new")
    assert names(out) == ["old.txt"] and names(tmp_path) == ["out"]


def test_replace_swaps_the_old_folder_for_the_new(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt), atomic_folder(out, replace=True) as tmp:
        (tmp / "new.txt").write_text("new")
        raise KeyboardInterrupt  # any exception: the previous result stays
    assert names(out) == ["old.txt"] and names(tmp_path) == ["out"]
    with atomic_folder(out, replace=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert names(out) == ["new.txt"] and names(tmp_path) == ["out"]  # no old folder left


def test_an_unwritable_parent_is_one_line(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder")
    with pytest.raises(UivnavError, match="cannot write the output folder .*file.txt/out"):
        with atomic_folder(blocker / "out"):
            pass
    assert names(tmp_path) == ["file.txt"]
