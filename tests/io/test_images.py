"""The image codecs: round trips, and fuzzed files (wrong mode, size, truncated bytes)."""

import io

import numpy as np
import pytest
from fuzzcheck import outcome
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from uivnav.errors import UivnavError
from uivnav.io.images import depth_to_mm, read_depth, read_ir, read_rgb, read_seg, write_depth

FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
READERS = {"rgb": read_rgb, "ir": read_ir, "depth": read_depth, "seg": read_seg}
ARRAYS = {  # mode -> (dtype, bands, high)
    "RGB": (np.uint8, 3, 256),
    "RGBA": (np.uint8, 4, 256),
    "LA": (np.uint8, 2, 256),
    "L": (np.uint8, 0, 4),
    "I;16": (np.uint16, 0, 65536),
    "1": (np.bool_, 0, 2),
}


def _png_bytes(mode: str, w: int, h: int, seed: int) -> bytes:
    """A PNG of ``mode`` (``P``: a palette image) with random pixels."""
    dtype, bands, high = ARRAYS["RGB" if mode == "P" else mode]
    shape = (h, w, bands) if bands else (h, w)
    arr = np.random.default_rng(seed).integers(0, high, shape).astype(dtype)
    img = Image.fromarray(arr)
    buf = io.BytesIO()
    (img.convert("P") if mode == "P" else img).save(buf, format="PNG")
    return buf.getvalue()


def test_round_trips(tmp_path):
    depth = np.array([[0.0, 1.2345], [65.535, 99.0]], np.float32)
    write_depth(depth, tmp_path / "d.png")
    np.testing.assert_allclose(
        read_depth(tmp_path / "d.png"), [[0, 1.234], [65.535, 65.535]], atol=1e-3
    )
    assert depth_to_mm(np.array([np.nan, -1.0, np.inf])).tolist() == [0, 0, 65535]
    Image.fromarray(np.full((3, 4), 2, np.uint8)).save(tmp_path / "s.png")
    assert read_seg(tmp_path / "s.png", (4, 3)).shape == (3, 4)
    rgba = np.zeros((3, 4, 4), np.uint8)
    Image.fromarray(rgba).save(tmp_path / "a.png")
    out = read_rgb(tmp_path / "a.png")
    assert out.shape == (3, 4, 3) and out.flags.writeable and out.flags.c_contiguous


def test_clear_errors(tmp_path):
    Image.new("L", (4, 3)).save(tmp_path / "l.png")
    with pytest.raises(UivnavError, match=r"mode 'L', expected 8-bit 'RGB'"):
        read_rgb(tmp_path / "l.png")
    with pytest.raises(UivnavError, match=r"is 4×3 px, expected 5×3"):
        read_seg(tmp_path / "l.png", (5, 3))
    with pytest.raises(UivnavError, match="16-bit"):
        read_depth(tmp_path / "l.png")
    with pytest.raises(UivnavError, match="does not exist"):
        read_ir(tmp_path / "none.png")


@FUZZ
@given(
    kind=st.sampled_from(sorted(READERS)),
    mode=st.sampled_from([None, None, *ARRAYS, "P"]),  # None: the kind's own mode
    size=st.one_of(st.just((4, 3)), st.tuples(st.integers(1, 12), st.integers(1, 12))),
    seed=st.integers(0, 2**16),
    cut=st.one_of(st.none(), st.none(), st.integers(0, 400)),
    junk=st.binary(max_size=16),
    expect=st.sampled_from([None, (4, 3)]),
)
def test_fuzzed_images_read_or_fail_in_one_line(
    tmp_path_factory, kind, mode, size, seed, cut, junk, expect
):
    """Any file in an image folder: a decoded array of the right type, or a one-line error."""
    mode = mode or {"rgb": "RGB", "ir": "RGB", "depth": "I;16", "seg": "L"}[kind]
    data = _png_bytes(mode, *size, seed)
    if cut is not None:
        data = data[:cut] + junk  # truncated or trailing garbage
    path = tmp_path_factory.mktemp("img") / "000001.png"
    path.write_bytes(data)
    arr = outcome(READERS[kind], path, expect)
    if arr is None:
        return
    assert expect is None or arr.shape[1::-1] == expect
    if kind in ("rgb", "ir"):
        assert arr.dtype == np.uint8 and arr.ndim == 3 and arr.shape[2] == 3
    elif kind == "depth":
        assert arr.dtype == np.float32 and arr.ndim == 2 and (arr >= 0).all()
    else:
        assert arr.dtype == np.uint8 and arr.ndim == 2 and arr.max() <= 2
