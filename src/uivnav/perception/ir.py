"""The intermediate representation: the paper's SegDepth image (Algorithm 1), pure numpy.

``d = clip(depth / max_depth, 0, 1)``; OOI pixels (seg == 1) get ``colormap(d)``, every other
pixel gets the grey ``(d, d, d)``; the two masked parts are summed into one ``uint8`` RGB image.
``d`` is quantised to 256 levels, ``i = floor(255·d + 0.5)``, and looked up in a precomputed
table. The colormap must have no grey entry, so an OOI pixel never looks like a non-OOI one.

The *seen* variant (the survey memory, :mod:`uivnav.perception.memory`): OOI pixels whose seabed
point has already been imaged are drawn as background grey, apart from new OOI; Algorithm 1 is
otherwise unchanged, so a policy trained on the paper's IR is drawn to new OOI only.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from uivnav.errors import UivnavError

DEFAULT_CMAP = "plasma"
OOI_ID = 1
LEVELS = 256


SUGGESTED_CMAPS = ("plasma", "viridis", "inferno", "magma", "turbo")
"""Colormaps without grey entries, named where an unknown one is refused."""


@lru_cache(maxsize=16)
def colormap_lut(cmap: str = DEFAULT_CMAP) -> np.ndarray:
    """The 256-entry ``uint8`` RGB table of a matplotlib colormap (entry ``i`` ↔ ``d = i/255``).

    Rejects colormaps with a grey entry (r == g == b after rounding). Read-only (cached).
    """
    from matplotlib import colormaps

    if cmap not in colormaps:
        raise UivnavError(
            f"unknown matplotlib colormap {cmap!r}; use e.g. {', '.join(SUGGESTED_CMAPS)}"
        )
    rgba = colormaps[cmap](np.linspace(0.0, 1.0, LEVELS))
    lut = np.round(rgba[:, :3] * 255.0).astype(np.uint8)
    grey = np.flatnonzero((lut[:, 0] == lut[:, 1]) & (lut[:, 1] == lut[:, 2]))
    if grey.size:
        i = int(grey[0])
        rgb = tuple(int(v) for v in lut[i])
        raise UivnavError(
            f"colormap {cmap!r} has grey entries (first at index {i}: {rgb}); OOI pixels would "
            "look like background — choose e.g. 'plasma' or 'viridis'"
        )
    lut.setflags(write=False)
    return lut


@lru_cache(maxsize=16)
def _table(cmap: str) -> np.ndarray:
    """512×3 table: rows 0..255 the grey ramp (non-OOI), rows 256..511 the colormap (OOI)."""
    grey = np.repeat(np.arange(LEVELS, dtype=np.uint8)[:, None], 3, axis=1)
    table = np.concatenate([grey, colormap_lut(cmap)])
    table.setflags(write=False)
    return table


def depth_levels(depth: np.ndarray, max_depth_m: float = 20.0) -> np.ndarray:
    """``floor(255 · clip(depth / max_depth, 0, 1) + 0.5)`` as ``uint16``; NaN counts as far."""
    if not max_depth_m > 0:
        raise UivnavError(f"max_depth_m must be positive, got {max_depth_m!r}")
    x = np.asarray(depth, dtype=np.float32) * np.float32(255.0 / max_depth_m)
    np.fmin(x, np.float32(255.0), out=x)  # fmin/fmax map NaN to the bound: NaN → far
    np.fmax(x, np.float32(0.0), out=x)
    x += np.float32(0.5)
    return x.astype(np.uint16)


def segdepth(
    depth: np.ndarray,
    seg: np.ndarray,
    max_depth_m: float = 20.0,
    cmap: str = DEFAULT_CMAP,
    seen: np.ndarray | None = None,
) -> np.ndarray:
    """Algorithm 1: the SegDepth image ``uint8 (..., H, W, 3)`` from depth (m) and class ids.

    ``depth`` and ``seg`` are ``(H, W)`` or a batch ``(N, H, W)`` of one shape; seg id 1 is the
    OOI (ids 0 sand and 2 obstacle are both "not OOI"). ``seen`` (bool, the same shape): OOI
    pixels already imaged, drawn as background (the seen variant).
    """
    depth = np.asarray(depth)
    seg = np.asarray(seg)
    if depth.ndim not in (2, 3):
        raise UivnavError(f"depth must be (H, W) or (N, H, W), got shape {depth.shape}")
    if seg.shape != depth.shape:
        raise UivnavError(f"seg shape {seg.shape} differs from depth shape {depth.shape}")
    idx = depth_levels(depth, max_depth_m)
    # colormap(d)·[OOI] + (d, d, d)·[not OOI]: the masks are disjoint, so the sum is one lookup
    # in the stacked table, offset by 256 on OOI pixels.
    ooi = seg == OOI_ID
    if seen is not None:
        seen = np.asarray(seen, bool)
        if seen.shape != seg.shape:
            raise UivnavError(f"seen mask shape {seen.shape} differs from seg shape {seg.shape}")
        ooi &= ~seen
    idx += ooi.astype(np.uint16) << 8
    return np.take(_table(cmap), idx, axis=0)
