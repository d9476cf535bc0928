import numpy as np
import pytest

from uivnav.errors import UivnavError
from uivnav.perception.ir import DEFAULT_CMAP, colormap_lut, segdepth


def test_algorithm1_on_hand_made_2x2():
    lut = colormap_lut("plasma")
    depth = np.array([[0.0, 10.0], [20.0, 40.0]], np.float32)  # d = 0, .5, 1, 1 (clipped)
    seg = np.array([[1, 0], [2, 1]], np.uint8)  # OOI, sand, obstacle, OOI
    ir = segdepth(depth, seg, max_depth_m=20.0, cmap="plasma")
    assert ir.dtype == np.uint8 and ir.shape == (2, 2, 3)
    np.testing.assert_array_equal(ir[0, 0], lut[0])  # OOI at d=0 → colormap(0)
    np.testing.assert_array_equal(ir[0, 1], [128, 128, 128])  # sand at d=.5 → grey 127.5 → 128
    np.testing.assert_array_equal(ir[1, 0], [255, 255, 255])  # obstacle at d=1 → white
    np.testing.assert_array_equal(ir[1, 1], lut[255])  # OOI beyond max depth → colormap(1)
    np.testing.assert_array_equal(lut[0], [13, 8, 135])  # matplotlib's plasma(0)


def test_sum_of_masked_parts_matches_paper_formulation():
    rng = np.random.default_rng(0)
    depth = rng.uniform(-1, 25, (2, 12, 16)).astype(np.float32)
    seg = rng.integers(0, 3, (2, 12, 16)).astype(np.uint8)
    lut = colormap_lut()
    d = np.clip(depth / 20.0, 0, 1)
    i = np.floor(d * 255 + 0.5).astype(int)
    ooi = (seg == 1)[..., None]
    expected = lut[i] * ooi + np.repeat(i[..., None], 3, -1) * ~ooi
    ir = segdepth(depth, seg)
    np.testing.assert_array_equal(ir, expected.astype(np.uint8))
    for n in range(2):  # batched == per frame
        np.testing.assert_array_equal(ir[n], segdepth(depth[n], seg[n]))


@pytest.mark.parametrize("cmap", [DEFAULT_CMAP, "viridis", "magma"])
def test_colormap_has_no_grey_entries(cmap):
    lut = colormap_lut(cmap)
    assert lut.shape == (256, 3)
    assert not ((lut[:, 0] == lut[:, 1]) & (lut[:, 1] == lut[:, 2])).any()


def test_ooi_pixels_never_grey():
    depth = np.linspace(0, 20, 256 * 4, dtype=np.float32).reshape(32, 32)
    ir = segdepth(depth, np.ones((32, 32), np.uint8))
    assert not ((ir[..., 0] == ir[..., 1]) & (ir[..., 1] == ir[..., 2])).any()


def test_colormap_with_grey_entries_rejected():
    with pytest.raises(UivnavError, match="grey"):
        colormap_lut("gray")
    with pytest.raises(UivnavError, match="unknown"):
        colormap_lut("no-such-map")


def test_nan_depth_counts_as_far():
    ir = segdepth(np.array([[np.nan, np.inf]], np.float32), np.zeros((1, 2), np.uint8))
    np.testing.assert_array_equal(ir, 255)


def test_bad_shapes_rejected():
    with pytest.raises(UivnavError, match="differs"):
        segdepth(np.zeros((4, 4)), np.zeros((4, 5), np.uint8))
    with pytest.raises(UivnavError, match="shape"):
        segdepth(np.zeros(4), np.zeros(4, np.uint8))
    with pytest.raises(UivnavError, match="max_depth_m"):
        segdepth(np.zeros((2, 2)), np.zeros((2, 2), np.uint8), max_depth_m=0)
