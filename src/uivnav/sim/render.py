"""Camera renderer: compiled heightfield ray marching of a survey site, with underwater optics.

A :class:`Scene` turns a :class:`~uivnav.sim.world.SiteMap` and a seed into a fine height grid
(≈5 cm: seabed relief, sand ripples, oyster shells or boulders inside OOI cells) with albedo and
shading textures; obstacles are vertical-walled blocks ``obstacle_height_m`` tall on their site
cells. :class:`Renderer` marches one ray per pixel (numba, parallel over image rows) against
that heightfield: a max-height mipmap lets it skip whole blocks the ray passes above (block to
block like a grid DDA, so a step's cost does not wait on the last one's arithmetic), then it
steps one fine cell at a time near the surface, and refines the hit by a bisection and a secant
step (wall hits are computed exactly on the cell boundary). It returns a :class:`Frame`:

- ``depth``: z-depth (distance along the optical axis) of the hit, ``camera.max_range_m`` where
  nothing is hit within range. It is the depth of the rendered geometry: against a 30-step
  bisection the median error is ~10 µm and 99 % of pixels are within 7 mm (features thinner
  than the 5 cm sampling step can be missed).
- ``seg``: the site class (0 sand, 1 OOI, 2 obstacle) of the cell that was hit; 0 off the site
  (the seabed continues as sand outside the site rectangle) and where nothing is hit.
- ``rgb``: the underwater image-formation model of :mod:`uivnav.sim.optics`,
  ``I = J·exp(−β_D·r) + B∞·(1 − exp(−β_B·r))`` per channel, with ``r`` the range along the ray
  and ``J = albedo · shading · E·exp(−K_d·depth below the surface)``; rays without a hit see the
  veiling light (brighter towards the surface). The last quarter of the range fades into the
  veiling light so the range limit is not a hard edge. An auto-exposed camera with a partial
  white balance, gamma 2, then (only when an ``rng`` is passed) per-frame gain jitter and
  Gaussian pixel noise drawn from that ``rng``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit, parallel_chunksize, prange
from scipy import ndimage

from uivnav.errors import UivnavError
from uivnav.files import save_png, write_text
from uivnav.sim.camera import CameraConfig, camera_to_world
from uivnav.sim.optics import DEFAULT_WATER, WaterType, water_type
from uivnav.sim.vehicle import Pose
from uivnav.sim.world import OBSTACLE, OOI, OOI_RELIEF_M, SAND, SiteMap

FINE_M = 0.05  # target size of a render-grid cell (m)
LEVEL_CELLS = (2, 8, 32, 128)  # block sizes (fine cells) of the max-height pyramid (× 4 each)
ENVELOPE_MARGIN_M = 0.01  # slack on the max grids
OUTSIDE_STEP = 4.0  # off-site sand is smooth: march it in coarser steps
SAND_TILE = 256  # periodic sand texture tile (fine cells)
SUN = np.array([0.35, 0.25, 0.90]) / np.linalg.norm([0.35, 0.25, 0.90])  # towards the sun
AMBIENT = 0.35
WALL_SEAM_M = 1.2  # spacing of the horizontal seams drawn on obstacle walls
FADE_FRACTION = 0.25  # share of the range that fades into the veiling light
SHADE_SCALE = 1.25  # shading is stored as uint8 · SHADE_SCALE / 255
LUT_STEP_M = 0.005  # resolution of the attenuation look-up tables
ROW_CHUNK = 4  # image rows a render thread takes at a time (dynamic scheduling)
CELL_DTYPE = np.dtype([("h", np.float32), ("rgba", np.uint8, (4,))])  # a render-grid cell


@dataclass(frozen=True)
class Frame:
    """One camera frame: RGB uint8 (H,W,3), z-depth float32 (H,W) metres, seg uint8 (H,W)."""

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray


# --- scene: heightfield and textures -----------------------------------------------------------


@dataclass
class Scene:
    """Render grids of a site. Arrays are indexed ``[j, i]`` with j = 0 at the *south* edge."""

    site: SiteMap
    seed: int
    fine_m: float
    cells: np.ndarray  # (Hf+2, Wf+2) CELL_DTYPE, edge-padded: "h" the surface without
    # obstacles (m), "rgba" uint8 albedo R, G, B and top-surface shading
    classes: np.ndarray  # (rows, cols) uint8, south-up
    relief: np.ndarray  # (rows, cols) float32, south-up
    tile_height: np.ndarray  # (P, P) float32 periodic sand ripples (for off-site seabed)
    tile_tex: np.ndarray  # (P, P, 4) uint8
    levels: np.ndarray  # (L, Hb+1, Wb+1) float32 block maxima (obstacles and a 1-cell border
    # in); level n fills [n, :rows_n, :cols_n], the rest is 1e3 (a ray at the site's far edge may
    # index one block past a level's last: it then descends instead of needing a clamp)
    max_height: float
    outside_max: float  # off-site sand never rises above this
    min_height: float


def _periodic_noise(rng: np.random.Generator, n: int, sigma_cells: float) -> np.ndarray:
    """Smooth periodic noise on an n×n tile (Gaussian-filtered in Fourier space), unit std."""
    k = np.fft.fftfreq(n)
    kk = k[:, None] ** 2 + k[None, :] ** 2
    spec = np.fft.fft2(rng.standard_normal((n, n))) * np.exp(-2.0 * (np.pi * sigma_cells) ** 2 * kk)
    out = np.real(np.fft.ifft2(spec))
    return (out - out.mean()) / (out.std() + 1e-12)


def _smooth_noise(rng: np.random.Generator, shape, sigma_cells: float) -> np.ndarray:
    n = ndimage.gaussian_filter(rng.standard_normal(shape).astype(np.float32), sigma_cells)
    return n / (n.std() + 1e-9)


def _shading(height: np.ndarray, cell_m: float, periodic: bool) -> np.ndarray:
    """Lambert shading (1 on flat ground) times a cheap crevice occlusion term."""
    if periodic:
        gy = (np.roll(height, -1, 0) - np.roll(height, 1, 0)) / (2 * cell_m)
        gx = (np.roll(height, -1, 1) - np.roll(height, 1, 1)) / (2 * cell_m)
    else:
        gy, gx = np.gradient(height, cell_m)
    norm = np.sqrt(gx * gx + gy * gy + 1.0)
    lam = np.maximum(0.0, (-gx * SUN[0] - gy * SUN[1] + SUN[2]) / norm)
    shade = (AMBIENT + (1 - AMBIENT) * lam) / (AMBIENT + (1 - AMBIENT) * SUN[2])
    mode = "wrap" if periodic else "nearest"
    cavity = ndimage.gaussian_filter(height, 0.1 / cell_m, mode=mode) - height
    return (shade * np.clip(1.0 - 3.0 * cavity, 0.5, 1.0)).astype(np.float32)


def _sand_tile(rng: np.random.Generator, f: float) -> tuple[np.ndarray, np.ndarray]:
    """Periodic sand: wavy ripples (~0.4–0.6 m, ±1 cm) and a pale beige grainy albedo."""
    p = SAND_TILE
    theta = rng.uniform(0, np.pi)
    wavelength = rng.uniform(0.4, 0.6)
    kx = round(p * f / wavelength * math.cos(theta))
    ky = round(p * f / wavelength * math.sin(theta))
    jj, ii = np.mgrid[0:p, 0:p].astype(np.float64)
    phase = 2 * np.pi * (kx * ii + ky * jj) / p + 1.6 * _periodic_noise(rng, p, 24.0)
    ripple = np.sin(phase) + 0.3 * np.sin(2 * phase)  # steeper lee side
    amp = 0.010 * (0.7 + 0.3 * _periodic_noise(rng, p, 40.0))
    height = (amp * ripple).astype(np.float32)
    patches = _periodic_noise(rng, p, 20.0)
    grain = rng.standard_normal((p, p))
    base = np.array([0.80, 0.72, 0.56])
    bright = 1.0 + 0.06 * patches + 0.05 * grain + 0.04 * ripple
    albedo = base[None, None, :] * bright[..., None]
    debris = rng.random((p, p)) < 0.01  # shell fragments and pebbles
    albedo[debris] *= rng.uniform(0.45, 0.8, size=(int(debris.sum()), 1))
    tex = np.concatenate([albedo, _shading(height, f, periodic=True)[..., None]], axis=-1)
    return height, tex.astype(np.float32)


def _bumps(rng, xs, ys, extent, cell, radius, aspect, height, power):
    """Max of elliptic domes on a jittered grid (a Worley-style field) at points (xs, ys).

    Returns the height and the index of the dome that gives it (-1 where none)."""
    ncx, ncy = int(extent[0] / cell) + 2, int(extent[1] / cell) + 2
    cx = (np.arange(ncx)[None, :] + rng.uniform(0.15, 0.85, (ncy, ncx))) * cell
    cy = (np.arange(ncy)[:, None] + rng.uniform(0.15, 0.85, (ncy, ncx))) * cell
    rad = rng.uniform(*radius, (ncy, ncx))
    asp = rng.uniform(*aspect, (ncy, ncx))
    hgt = rng.uniform(*height, (ncy, ncx))
    ang = rng.uniform(0, np.pi, (ncy, ncx))
    ca, sa = np.cos(ang), np.sin(ang)
    gi, gj = (xs / cell).astype(np.int64), (ys / cell).astype(np.int64)
    out = np.zeros(xs.shape, np.float64)
    ident = np.full(xs.shape, -1, np.int64)
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            ci, cj = np.clip(gi + di, 0, ncx - 1), np.clip(gj + dj, 0, ncy - 1)
            dx, dy = xs - cx[cj, ci], ys - cy[cj, ci]
            u = (ca[cj, ci] * dx + sa[cj, ci] * dy) / (rad[cj, ci] * asp[cj, ci])
            v = (-sa[cj, ci] * dx + ca[cj, ci] * dy) / rad[cj, ci]
            h = hgt[cj, ci] * np.maximum(0.0, 1.0 - (u * u + v * v)) ** power
            better = h > out
            out[better] = h[better]
            ident[better] = (cj * ncx + ci)[better]
    return out, ident


def _per_dome(rng: np.random.Generator, ident: np.ndarray, n: int) -> np.ndarray:
    """``n`` uniform numbers per dome id (a hashed lookup into a small random table)."""
    table = rng.random((n, 1 << 16))
    return table[:, (ident * 2654435761) % (1 << 16)]


def _ooi_relief(rng, kind, xs, ys, extent, taper, cluster, field):
    """Height (m) and albedo (N,3) of OOI cells: oyster shells or boulders over rubble.

    ``field(sigma_m)`` gives smooth unit noise sampled at the cells."""
    grain = rng.standard_normal(xs.shape[0])
    if kind == "oyster":
        h1, id1 = _bumps(rng, xs, ys, extent, 0.12, (0.04, 0.075), (1.3, 2.1), (0.05, 0.14), 0.5)
        h2, id2 = _bumps(rng, xs, ys, extent, 0.16, (0.05, 0.08), (1.2, 1.9), (0.03, 0.10), 0.5)
        use2 = h2 > h1
        shell = np.where(use2, h2, h1) * cluster
        tone, bright = _per_dome(rng, np.where(use2, id2 + 7_919, id1), 2)
        base = 0.03 + 0.01 * grain
        height = np.maximum(shell, base) * taper + 0.008 * grain
        colour = np.where(
            tone[:, None] < 0.15,
            [0.72, 0.69, 0.62],  # bleached shell
            np.where(tone[:, None] < 0.35, [0.30, 0.27, 0.22], [0.52, 0.46, 0.38]),
        )
        colour = colour * (0.8 + 0.35 * bright)[:, None]
        colour[shell < base] = [0.36, 0.32, 0.26]  # shell rubble between the shells
        colour = colour * (1.0 + 0.12 * grain)[:, None]
    else:
        h1, id1 = _bumps(rng, xs, ys, extent, 0.85, (0.28, 0.45), (1.0, 1.5), (0.3, 0.75), 0.35)
        h2, _ = _bumps(rng, xs, ys, extent, 0.25, (0.06, 0.12), (1.0, 1.6), (0.04, 0.12), 0.5)
        rough = (0.025 * field(0.06) + 0.04 * field(0.2)) * (h1 > 0.02)
        boulder = h1 * cluster + rough
        base = 0.04 + 0.01 * grain
        height = np.maximum(np.maximum(boulder, h2), base) * taper
        tone, bright = _per_dome(rng, id1, 2)
        colour = np.where(tone[:, None] < 0.3, [0.30, 0.33, 0.25], [0.36, 0.32, 0.28])  # algae
        colour = colour * (0.85 + 0.3 * bright)[:, None]
        colour[boulder < np.maximum(h2, base)] = [0.46, 0.43, 0.38]  # gravel
        colour = colour * (1.0 + 0.10 * grain + 0.08 * field(0.1))[:, None]
    return np.clip(height, 0.0, OOI_RELIEF_M[kind]), colour


def build_scene(site: SiteMap, seed: int = 0) -> Scene:
    """Procedural render grids for ``site``; the same site and seed give the same scene."""
    rng = np.random.default_rng(seed)
    k = max(1, round(site.resolution_m / FINE_M))
    f = site.resolution_m / k
    classes = np.ascontiguousarray(site.classes[::-1])
    relief = np.ascontiguousarray(site.relief[::-1], dtype=np.float32)
    hf, wf = site.rows * k, site.cols * k
    cls_f = np.repeat(np.repeat(classes, k, 0), k, 1)
    # seabed relief, bilinear between coarse cell centres
    jv = ((np.arange(hf) + 0.5) * f / site.resolution_m - 0.5)[:, None]
    iu = ((np.arange(wf) + 0.5) * f / site.resolution_m - 0.5)[None, :]
    relief_f = ndimage.map_coordinates(
        relief, np.broadcast_arrays(jv, iu), order=1, mode="nearest"
    ).astype(np.float32)
    tile_h, tile_t = _sand_tile(rng, f)
    tj, ti = np.arange(hf) % SAND_TILE, np.arange(wf) % SAND_TILE
    sand_h = tile_h[np.ix_(tj, ti)]
    albedo = tile_t[np.ix_(tj, ti)][..., :3].copy()
    height = relief_f + np.where(cls_f == SAND, sand_h, 0.0).astype(np.float32)

    ooi = cls_f == OOI
    if ooi.any():
        jj, ii = np.nonzero(ooi)
        xs, ys = (ii + 0.5) * f, (jj + 0.5) * f
        inside_m = ndimage.distance_transform_edt(ooi)[ooi] * f
        taper = np.clip(0.45 + inside_m / 0.6, 0.0, 1.0)

        def field(sigma_m: float) -> np.ndarray:
            return _smooth_noise(rng, ooi.shape, sigma_m / f)[ooi]

        cluster = np.clip(1.0 + 0.3 * field(0.6), 0.4, 1.4)
        extent = (wf * f, hf * f)
        ooi_h, ooi_albedo = _ooi_relief(rng, site.ooi, xs, ys, extent, taper, cluster, field)
        height[ooi] += ooi_h.astype(np.float32)
        albedo[ooi] = ooi_albedo

    obst = cls_f == OBSTACLE
    if obst.any():
        rust = _smooth_noise(rng, obst.shape, 0.25 / f)[obst]
        streak = _smooth_noise(rng, obst.shape, 0.05 / f)[obst]
        dark = np.array([0.16, 0.14, 0.13])
        orange = np.array([0.55, 0.28, 0.13])
        mix = np.clip(0.5 + 0.6 * rust, 0.0, 1.0)[:, None]
        albedo[obst] = (dark * (1 - mix) + orange * mix) * (1.0 + 0.15 * streak)[:, None]

    tex = _rgba8(albedo, _shading(height, f, periodic=False))

    # max-mipmap: per block the highest point any ray position inside it can meet (bilinear
    # patches reach one cell beyond a block, hence the 3×3 filter first)
    envelope = height + ENVELOPE_MARGIN_M
    envelope[obst] += site.obstacle_height_m
    envelope = ndimage.maximum_filter(envelope, size=3, mode="nearest")
    levels = []
    for b in LEVEL_CELLS:
        nb_j, nb_i = -(-hf // b), -(-wf // b)
        padded = np.full((nb_j * b, nb_i * b), -1e3, np.float32)
        padded[:hf, :wf] = envelope
        levels.append(padded.reshape(nb_j, b, nb_i, b).max(axis=(1, 3)))
    stack = np.full((len(levels), levels[0].shape[0] + 1, levels[0].shape[1] + 1), 1e3, np.float32)
    for n, lv in enumerate(levels):
        stack[n, : lv.shape[0], : lv.shape[1]] = lv
    edge = np.concatenate([relief[0], relief[-1], relief[:, 0], relief[:, -1]])
    return Scene(
        site=site,
        seed=seed,
        fine_m=f,
        cells=_cells(np.pad(height, 1, mode="edge"), np.pad(tex, ((1, 1), (1, 1), (0, 0)), "edge")),
        classes=classes,
        relief=relief,
        tile_height=np.ascontiguousarray(tile_h),
        tile_tex=_rgba8(tile_t[..., :3], tile_t[..., 3]),
        levels=stack,
        max_height=float(envelope.max()),
        outside_max=float(edge.max() + np.abs(tile_h).max() + ENVELOPE_MARGIN_M),
        min_height=float(min(height.min(), relief.min() - np.abs(tile_h).max())),
    )


def _cells(height: np.ndarray, rgba: np.ndarray) -> np.ndarray:
    """Height (m) and uint8 RGBA grids in the kernel's one-grid layout (CELL_DTYPE)."""
    cells = np.empty(height.shape, CELL_DTYPE)
    cells["h"] = height
    cells["rgba"] = rgba
    return cells


def _rgba8(albedo: np.ndarray, shade: np.ndarray) -> np.ndarray:
    """Albedo (…,3) in 0..1 and shading (…) in 0..SHADE_SCALE → uint8 RGBA."""
    out = np.concatenate([albedo, shade[..., None] / SHADE_SCALE], axis=-1)
    return np.ascontiguousarray(np.clip(np.round(out * 255.0), 0, 255).astype(np.uint8))


# --- the compiled kernel ---------------------------------------------------------------------
# Grids are padded by one cell on every side (index = cell + 1) so bilinear lookups need no
# clamping; textures are uint8 RGBA (albedo · 255, shading · 255 / SHADE_SCALE). On the site the
# kernel reads one CELL_DTYPE grid: a cell's height and its RGBA share 8 bytes, so the texture
# lookup at a hit finds in cache the lines that the march and the refinement just read there
# (separate height and texture grids cost a cache miss per hit pixel).
RGBA_BYTE = CELL_DTYPE.fields["rgba"][1]  # offset of the RGBA bytes in a cell

# params: scalar inputs of the kernel, in this order
P_FINE, P_RES, P_OBST_H, P_MAX_H, P_OUT_MAX, P_RANGE, P_STEP, P_SIGMA, P_LUT_Z0, P_STRIDE = range(
    10
)

_U64_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_U64_M1 = np.uint64(0xBF58476D1CE4E5B9)
_U64_M2 = np.uint64(0x94D049BB133111EB)
_U64_FIVE_BITS = np.uint64(sum(0x1F << (10 * k) for k in range(6)))  # 5-bit fields at 0, 10, …
_U64_7 = np.uint64(0x7F)
NOISE_BITS = 20  # hash bits per channel: four 5-bit uniforms
NOISE_MEAN = 62.0  # mean of the sum of four uniforms on 0..31 …
NOISE_INV_STD = 1.0 / math.sqrt(4 * (32**2 - 1) / 12.0)  # … and 1 / its standard deviation


@njit(cache=True, fastmath=True, inline="always")
def _grid_position(x, y, inv_f):
    """Padded-grid cell (i0, j0) below-left of (x, y) and the bilinear fractions (fu, fv): cell
    centre i sits at u = i + 1 (the grids are padded by one cell)."""
    u = x * inv_f + 0.5
    v = y * inv_f + 0.5
    i0 = int(math.floor(u))
    j0 = int(math.floor(v))
    return i0, j0, u - i0, v - j0


@njit(cache=True, fastmath=True, inline="always")
def _site_surface(x, y, cells, classes, inv_f, inv_res, obst_h):
    """Height of the rendered surface at (x, y) on the site and the class of its cell.

    x, y >= 0 here, so int() is floor (cheaper); min() catches rounding at the far edge. The
    hot loads index with uint64: numba then leaves out its negative-index wrap-around."""
    rows, cols = classes.shape
    ci = min(int(x * inv_res), cols - 1)
    cj = min(int(y * inv_res), rows - 1)
    u = x * inv_f + 0.5  # padded index space: cell centre i sits at u = i + 1
    v = y * inv_f + 0.5
    i0 = int(u)
    j0 = int(v)
    fu = u - i0
    fv = v - j0
    j0u, j1u = np.uint64(j0), np.uint64(j0 + 1)
    i0u, i1u = np.uint64(i0), np.uint64(i0 + 1)
    h = (cells[j0u, i0u].h * (1 - fu) + cells[j0u, i1u].h * fu) * (1 - fv) + (
        cells[j1u, i0u].h * (1 - fu) + cells[j1u, i1u].h * fu
    ) * fv
    cls = classes[np.uint64(cj), np.uint64(ci)]
    if cls == OBSTACLE:
        h += obst_h
    return h, cls


@njit(cache=True, fastmath=True, inline="always")
def _surface(x, y, cells, classes, relief, tile_h, inv_f, inv_res, obst_h):
    """Height of the rendered surface at (x, y) and the class of its site cell (0 off-site)."""
    rows, cols = classes.shape
    ci = int(math.floor(x * inv_res))
    cj = int(math.floor(y * inv_res))
    if 0 <= ci < cols and 0 <= cj < rows:
        return _site_surface(x, y, cells, classes, inv_f, inv_res, obst_h)
    i0, j0, fu, fv = _grid_position(x, y, inv_f)
    p = tile_h.shape[0]
    ia, ib, ja, jb = i0 % p, (i0 + 1) % p, j0 % p, (j0 + 1) % p
    h = (tile_h[ja, ia] * (1 - fu) + tile_h[ja, ib] * fu) * (1 - fv) + (
        tile_h[jb, ia] * (1 - fu) + tile_h[jb, ib] * fu
    ) * fv
    return relief[min(max(cj, 0), rows - 1), min(max(ci, 0), cols - 1)] + h, np.uint8(SAND)


@njit(cache=True, fastmath=True, inline="always")
def _bilerp_byte(src, ia, ib, ja, jb, k, w00, w01, w10, w11):
    """Byte ``k`` of texels [ja|jb, ia|ib] of ``src`` blended with the weights, /255, float32."""
    return np.float32(
        (
            w00 * np.float32(src[ja, ia, k])
            + w01 * np.float32(src[ja, ib, k])
            + w10 * np.float32(src[jb, ia, k])
            + w11 * np.float32(src[jb, ib, k])
        )
        * (1.0 / 255.0)
    )


@njit(cache=True, fastmath=True, inline="always")
def _texel(x, y, cell_bytes, tile_tex, inv_f, width_m, height_m):
    """Bilinear albedo R, G, B and shading at (x, y), a tuple of four float32.

    On the site it reads the cells as plain bytes (``cell_bytes``, the (rows, cols, 8) uint8
    view of the CELL_DTYPE grid, ~1.5 % faster per frame than the record field ``.rgba``), off
    it the periodic sand tile (``tile_tex``, (P, P, 4) uint8): one bilinear blend serves both.
    A tuple rather than an output array: ~2 % faster per frame."""
    i0, j0, fu, fv = _grid_position(x, y, inv_f)
    w00, w01 = (1 - fu) * (1 - fv), fu * (1 - fv)
    w10, w11 = (1 - fu) * fv, fu * fv
    if 0.0 <= x < width_m and 0.0 <= y < height_m:
        src, first = cell_bytes, RGBA_BYTE
        ia, ib, ja, jb = i0, i0 + 1, j0, j0 + 1
    else:
        src, first = tile_tex, 0
        p = tile_tex.shape[0]
        ia, ib, ja, jb = i0 % p, (i0 + 1) % p, j0 % p, (j0 + 1) % p
    ia, ib, ja, jb = np.uint64(ia), np.uint64(ib), np.uint64(ja), np.uint64(jb)
    r = _bilerp_byte(src, ia, ib, ja, jb, np.uint64(first), w00, w01, w10, w11)
    g = _bilerp_byte(src, ia, ib, ja, jb, np.uint64(first + 1), w00, w01, w10, w11)
    b = _bilerp_byte(src, ia, ib, ja, jb, np.uint64(first + 2), w00, w01, w10, w11)
    shade = _bilerp_byte(src, ia, ib, ja, jb, np.uint64(first + 3), w00, w01, w10, w11)
    return r, g, b, np.float32(shade * SHADE_SCALE)


@njit(cache=True, fastmath=True, inline="always")
def _enter_rect(px, py, dx, dy, width_m, height_m):
    """Ray parameter at which a ray from (px, py) outside the rectangle enters it (1e30: never)."""
    t0, t1 = 0.0, 1e30
    if abs(dx) < 1e-12:
        if not 0.0 <= px < width_m:
            return 1e30
    else:
        ta, tb = -px / dx, (width_m - px) / dx
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    if abs(dy) < 1e-12:
        if not 0.0 <= py < height_m:
            return 1e30
    else:
        ta, tb = -py / dy, (height_m - py) / dy
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return t0 if t0 <= t1 else 1e30


@njit(cache=True, fastmath=True, inline="always")
def _noise_sums(seed, idx):
    """Noise draws of pixel ``idx``: channel k's sum of four uniforms (0..31 each) is in bits
    20k..20k+6 of the result.

    One splitmix64 hash a pixel gives all three channels (its bits 20k..20k+19, four 5-bit
    fields a channel), summed in place in 10-bit slots (six shift/mask/adds for all three
    sums): a hash per channel and 16-bit fields cost ~2 % of the frame time more.
    """
    z = seed + np.uint64(idx) * _U64_GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _U64_M1
    z = (z ^ (z >> np.uint64(27))) * _U64_M2
    z = z ^ (z >> np.uint64(31))
    pairs = (z & _U64_FIVE_BITS) + ((z >> np.uint64(5)) & _U64_FIVE_BITS)
    return pairs + (pairs >> np.uint64(10))


@njit(cache=True, fastmath=True, inline="always")
def _encode(val, gain, noise_sigma, sums, k):
    """Linear value → gamma-2 uint8 with gain and (if sigma > 0) the Gaussian-like noise of
    channel ``k`` from :func:`_noise_sums` (Irwin–Hall(4), scaled to zero mean, unit variance)."""
    v = math.sqrt(max(val * gain, 0.0))
    if noise_sigma > 0.0:
        u = float((sums >> np.uint64(NOISE_BITS * k)) & _U64_7)
        v += noise_sigma * (u - NOISE_MEAN) * NOISE_INV_STD
    return np.uint8(min(max(v * 255.0 + 0.5, 0.0), 255.0))


@njit(cache=True, fastmath=True)
def _render_row(
    r, rays, rot, origin, cells, cell_bytes, classes, relief, tile_h, tile_tex, levels,
    level_cells, params, sun, b_inf, lut_range, lut_z, noise_seed, gain, rgb, depth, seg,
):  # fmt: skip
    """Render image row ``r`` into ``rgb``, ``depth`` and ``seg``."""
    f, res, obst_h = params[P_FINE], params[P_RES], params[P_OBST_H]
    max_height, outside_max, max_range = params[P_MAX_H], params[P_OUT_MAX], params[P_RANGE]
    fine_step, noise_sigma, lut_z0 = params[P_STEP], params[P_SIGMA], params[P_LUT_Z0]
    img_w = rays.shape[1]
    rows, cols = classes.shape
    width_m, height_m = cols * res, rows * res
    n_levels = level_cells.shape[0]
    inv_f, inv_res, inv_lut = 1.0 / f, 1.0 / res, 1.0 / LUT_STEP_M
    n_lut_r, n_lut_z = lut_range.shape[0] - 1, lut_z.shape[0] - 1
    inv_bm, bm_m = np.empty(n_levels), np.empty(n_levels)  # per level: 1 / block size, size (m)
    for k in range(n_levels):
        inv_bm[k] = inv_f / level_cells[k]
        bm_m[k] = level_cells[k] * f
    ox, oy, oz = origin[0], origin[1], origin[2]
    flat = AMBIENT + (1 - AMBIENT) * sun[2]
    fade_len = FADE_FRACTION * max_range
    for c in range(img_w):
        rx, ry, rz = rays[r, c, 0], rays[r, c, 1], rays[r, c, 2]
        dx = rot[0, 0] * rx + rot[0, 1] * ry + rot[0, 2] * rz
        dy = rot[1, 0] * rx + rot[1, 1] * ry + rot[1, 2] * rz
        dz = rot[2, 0] * rx + rot[2, 1] * ry + rot[2, 2] * rz
        dnorm = math.sqrt(dx * dx + dy * dy + dz * dz)
        dxy = math.sqrt(dx * dx + dy * dy)
        ds_fine = fine_step * f / max(dxy, abs(dz))
        inv_dx = 1.0 / dx if abs(dx) > 1e-12 else 1e30  # (1e30: never crosses)
        inv_dy = 1.0 / dy if abs(dy) > 1e-12 else 1e30
        inv_ndz = -1.0 / dz if dz < -1e-12 else 1e30  # 1 / (descent rate); huge if not descending
        ahead_x, ahead_y = int(dx > 0.0), int(dy > 0.0)  # block side the ray leaves through
        # --- march; s is the z-depth (camera-frame rays have z = 1). Invariant: the ray is
        # above the surface on [0, s_lo]; f_lo = height above it at s_lo (< 0: not known).
        s = 0.0
        if dz < 0.0 and oz > max_height:
            s = (oz - max_height) * inv_ndz
        s_lo, f_lo, c_lo = s, -1.0, np.uint8(0)
        f_hi, c_hi = 0.0, np.uint8(0)
        lvl = n_levels - 1
        bi, bj = -1, -1  # the ray's block at level lvl (bi < 0: find it from the position)
        step_x, step_y = 2 * ahead_x - 1, 2 * ahead_y - 1
        hit = False
        while s < max_range:
            px = ox + s * dx
            py = oy + s * dy
            pz = oz + s * dz
            if dz >= 0.0 and pz > max_height:
                break
            step = ds_fine
            on_site = 0.0 <= px < width_m and 0.0 <= py < height_m
            if not on_site:
                # off the site: sand no higher than outside_max until the ray enters the site
                t_in = _enter_rect(px, py, dx, dy, width_m, height_m)
                bi = -1
                if pz > outside_max:
                    t_down = (pz - outside_max) * inv_ndz
                    if t_in >= 1e30 and t_down >= 1e30:
                        break
                    s_lo, f_lo = s, -1.0
                    s += min(t_in, t_down) + 1e-6
                    continue
                step = min(OUTSIDE_STEP * ds_fine, t_in + 1e-6)
            elif lvl >= 0:
                # max-mipmap traversal: skip whole blocks the ray passes above. The hot loads
                # here and in _site_surface index with uint64 (all indices are >= 0 there):
                # numba then leaves out its negative-index wrap-around (shorter address math)
                lv = np.uint64(lvl)
                if bi < 0 or bj < 0:
                    ib = inv_bm[lv]
                    bi = int(px * ib)  # on the site: at most one past the level's last block
                    bj = int(py * ib)
                m = levels[lv, np.uint64(bj), np.uint64(bi)]
                while pz <= m and lvl > 0:  # below this block's top: try its child, same s
                    lvl -= 1
                    lv = np.uint64(lvl)
                    ib = inv_bm[lv]
                    bi = int(px * ib)
                    bj = int(py * ib)
                    m = levels[lv, np.uint64(bj), np.uint64(bi)]
                if pz > m:
                    # block exits in absolute ray parameters: they depend on the block index
                    # only, so a step to the next block at this level is a short chain (DDA)
                    bm = bm_m[lv]
                    sx = ((bi + ahead_x) * bm - ox) * inv_dx if inv_dx < 1e29 else 1e30
                    sy = ((bj + ahead_y) * bm - oy) * inv_dy if inv_dy < 1e29 else 1e30
                    s_exit = min(sx, sy)
                    t_down = (pz - m) * inv_ndz
                    s_lo, f_lo = s, -1.0
                    if s_exit - s <= t_down:
                        s = max(s_exit, s) + 1e-6
                        # climb only into a parent block not yet tried (parents hold 4 × 4)
                        if sx <= sy:
                            climb = (bi >> 2) != ((bi + step_x) >> 2)
                            bi += step_x
                        else:
                            climb = (bj >> 2) != ((bj + step_y) >> 2)
                            bj += step_y
                        if climb and lvl < n_levels - 1:
                            lvl += 1
                            bi >>= 2
                            bj >>= 2
                        continue
                    s += t_down
                    lvl -= 1
                    bi = -1
                    continue
                lvl = -1  # below a level-0 block's top: step finely from here
                bi = -1
            if on_site:
                h, cls = _site_surface(px, py, cells, classes, inv_f, inv_res, obst_h)
            else:
                h, cls = _surface(px, py, cells, classes, relief, tile_h, inv_f, inv_res, obst_h)
            above = pz - h
            if above <= 0.0:
                hit = True
                f_hi, c_hi = above, cls
                break
            s_lo, f_lo, c_lo = s, above, cls
            s += step
            if above > 0.1:
                lvl = 0
                bi = -1
        # --- refine: bisect, then an exact wall crossing or a secant step ---
        bg_gain = min(max(1.0 + 0.6 * dz / dnorm, 0.4), 1.6)
        lo, hi, s_hit, wall = s_lo, s, s, False
        if hit:
            if f_lo < 0.0:
                h, c_lo = _surface(
                    ox + lo * dx, oy + lo * dy, cells, classes, relief, tile_h, inv_f, inv_res,
                    obst_h,
                )  # fmt: skip
                f_lo = max(oz + lo * dz - h, 1e-9)
            n_bisect = 1
            k = 0
            while k < n_bisect:
                mid = 0.5 * (lo + hi)
                qx, qy = ox + mid * dx, oy + mid * dy
                # on the site the lean lookup: calling _surface here measured ~4 % slower a frame
                if 0.0 <= qx < width_m and 0.0 <= qy < height_m:
                    h, cls = _site_surface(qx, qy, cells, classes, inv_f, inv_res, obst_h)
                else:
                    h, cls = _surface(
                        qx, qy, cells, classes, relief, tile_h, inv_f, inv_res, obst_h
                    )
                above = oz + mid * dz - h
                if above <= 0.0:
                    hi, f_hi, c_hi = mid, above, cls
                else:
                    lo, f_lo, c_lo = mid, above, cls
                k += 1
                if k == n_bisect and c_lo != c_hi and c_hi != OBSTACLE and n_bisect < 12:
                    n_bisect = 12  # a class edge inside the bracket: localise it
            if c_hi == OBSTACLE and c_lo != OBSTACLE:
                wall = True  # entered through a wall: it lies on a site-cell boundary
                xl, yl, xh, yh = ox + lo * dx, oy + lo * dy, ox + hi * dx, oy + hi * dy
                ci_lo, ci_hi = int(math.floor(xl * inv_res)), int(math.floor(xh * inv_res))
                if ci_lo != ci_hi:
                    s_hit = (max(ci_lo, ci_hi) * res - ox) * inv_dx
                else:
                    cj_lo, cj_hi = int(math.floor(yl * inv_res)), int(math.floor(yh * inv_res))
                    s_hit = (max(cj_lo, cj_hi) * res - oy) * inv_dy
                s_hit = min(max(s_hit, lo), hi)
            elif c_lo != c_hi:
                s_hit = hi
            else:
                s_hit = lo + (hi - lo) * f_lo / (f_lo - f_hi)
            if s_hit > max_range:
                hit = False
        sums = _noise_sums(noise_seed, r * img_w + c) if noise_sigma > 0.0 else np.uint64(0)
        if not hit:
            depth[r, c] = max_range
            seg[r, c] = SAND
            for k in range(3):
                rgb[r, c, k] = _encode(b_inf[k] * bg_gain, gain[k], noise_sigma, sums, k)
            continue
        depth[r, c] = s_hit
        seg[r, c] = c_hi
        pz = oz + s_hit * dz
        s_tex = hi if wall else s_hit  # walls: sample the obstacle cell, not its neighbour
        px, py = ox + s_tex * dx, oy + s_tex * dy
        texel = _texel(px, py, cell_bytes, tile_tex, inv_f, width_m, height_m)
        shade = texel[3]
        if wall:
            xl, yl = ox + lo * dx, oy + lo * dy
            nx, ny = 0.0, 0.0
            ci_lo, ci_hi = int(math.floor(xl * inv_res)), int(math.floor(px * inv_res))
            if ci_lo != ci_hi:
                nx = 1.0 if ci_lo > ci_hi else -1.0
            else:
                ny = 1.0 if yl > py else -1.0
            lam = max(0.0, nx * sun[0] + ny * sun[1])
            h_top, _ = _surface(px, py, cells, classes, relief, tile_h, inv_f, inv_res, obst_h)
            above_base = pz - (h_top - obst_h)
            fouling = 0.55 + 0.45 * min(1.0, max(0.0, above_base / 1.5))  # darker near the bed
            if (above_base % WALL_SEAM_M) < 0.06:  # plate seams: the walls look man-made
                fouling *= 0.7
            shade = (AMBIENT + (1 - AMBIENT) * lam) / flat * fouling
        ir = min(int(s_hit * dnorm * inv_lut + 0.5), n_lut_r)
        iz = min(max(int((pz - lut_z0) * inv_lut + 0.5), 0), n_lut_z)
        w = min(1.0, (max_range - s_hit) / fade_len)
        w = w * w * (3.0 - 2.0 * w)
        for k in range(3):
            direct = texel[k] * shade * lut_z[iz, k] * lut_range[ir, k]
            val = w * (direct + lut_range[ir, 3 + k]) + (1.0 - w) * b_inf[k] * bg_gain
            rgb[r, c, k] = _encode(val, gain[k], noise_sigma, sums, k)


@njit(parallel=True, cache=True, fastmath=True)
def _render_kernel(
    rays, rot, origin, cells, cell_bytes, classes, relief, tile_h, tile_tex, levels,
    level_cells, params, sun, b_inf, lut_range, lut_z, noise_seed, gain, rgb, depth, seg,
):  # fmt: skip
    n = rays.shape[0]
    stride = int(params[P_STRIDE])
    for i in prange(n):
        # rows are visited in a strided order so every thread gets sky, seabed and near rows
        _render_row(
            (i * stride) % n, rays, rot, origin, cells, cell_bytes, classes, relief, tile_h,
            tile_tex, levels, level_cells, params, sun, b_inf, lut_range, lut_z,
            noise_seed, gain, rgb, depth, seg,
        )  # fmt: skip


# --- the renderer ----------------------------------------------------------------------------


class Renderer:
    """Renders :class:`Frame` s of a site seen by the vehicle's camera.

    ``seed`` fixes the procedural scene (shell and rock layout, textures); ``water`` is a
    preset name or a :class:`~uivnav.sim.optics.WaterType` and may be changed between frames.
    ``white_balance`` (0 none … 1 full) is how much the camera corrects the colour cast of the
    light at the seabed; ``noise_sigma`` (pixel noise, in 0..1 image units) and ``gain_jitter``
    (per-frame gain) apply when :meth:`render` gets an ``rng``; ``fine_step`` is the march step
    near the surface, in render cells.
    """

    def __init__(
        self,
        site: SiteMap,
        camera: CameraConfig | None = None,
        water: str | WaterType = DEFAULT_WATER,
        seed: int = 0,
        *,
        white_balance: float = 0.5,
        noise_sigma: float = 0.012,
        gain_jitter: float = 0.03,
        fine_step: float = 1.0,
    ) -> None:
        if not 0.0 <= white_balance <= 1.0:
            raise UivnavError(f"white_balance must be in [0, 1], got {white_balance}")
        if noise_sigma < 0 or gain_jitter < 0:
            raise UivnavError(
                f"noise_sigma and gain_jitter must be ≥ 0, got {noise_sigma}, {gain_jitter}"
            )
        if not 0.1 <= fine_step <= 2.0:
            raise UivnavError(f"fine_step must be in [0.1, 2] cells, got {fine_step}")
        self.site = site
        self.camera = camera or CameraConfig()
        self.seed = int(seed)
        self.white_balance = float(white_balance)
        self.noise_sigma = float(noise_sigma)
        self.gain_jitter = float(gain_jitter)
        self.fine_step = float(fine_step)
        self.scene = build_scene(site, self.seed)
        self._rays = np.ascontiguousarray(self.camera.pixel_rays(), np.float32)
        cells = self.scene.cells
        self._cell_bytes = cells.view(np.uint8).reshape(*cells.shape, -1)
        self._level_cells = np.array(LEVEL_CELLS, np.int64)
        self._sun = SUN.astype(np.float64)
        h = self.camera.height
        self._row_stride = next(k for k in range(int(0.618 * h), 2 * h) if math.gcd(k, h) == 1)
        self.water = water

    @property
    def water(self) -> WaterType:
        return self._water

    @water.setter
    def water(self, value: str | WaterType) -> None:
        w = water_type(value)
        beta_d, beta_b, b_inf, k_d = w.as_array().astype(np.float64)
        # auto exposure at the seabed (z = 0, water_depth_m down) and a partial white balance;
        # the light at a hit at height z is then light · exp(K_d·z)
        ref = np.exp(-k_d * self.site.water_depth_m)
        light = (ref / ref.max()) ** (1.0 - self.white_balance)
        sc = self.scene
        z = (
            sc.min_height
            - 0.5
            + LUT_STEP_M * np.arange(int((sc.max_height - sc.min_height + 1.0) / LUT_STEP_M) + 2)
        )
        reach = self.camera.max_range_m * float(np.linalg.norm(self._rays, axis=-1).max()) + 1.0
        r = LUT_STEP_M * np.arange(int(reach / LUT_STEP_M) + 2)[:, None]
        self._water = w
        self._b_inf = b_inf
        self._lut_z = np.ascontiguousarray(light * np.exp(k_d * z[:, None]), np.float32)
        self._lut_z0 = float(z[0])
        self._lut_range = np.ascontiguousarray(
            np.concatenate([np.exp(-beta_d * r), b_inf * (1.0 - np.exp(-beta_b * r))], axis=1),
            np.float32,
        )

    def render(self, pose: Pose, rng: np.random.Generator | None = None) -> Frame:
        """Render the camera view at ``pose``; ``rng`` adds sensor noise (None: noise-free)."""
        if not all(math.isfinite(v) for v in (pose.x, pose.y, pose.z, pose.heading, pose.pitch)):
            raise UivnavError(f"cannot render a pose that is not finite: {pose}")
        cam = self.camera
        rot = camera_to_world(pose.heading, pose.pitch, cam.tilt_down_deg)
        if rng is None:
            gain = np.ones(3)
            seed, sigma = np.uint64(0), 0.0
        else:
            z = rng.normal(size=4)  # the same draws as normal() then normal(size=3)
            gain = 1.0 + self.gain_jitter * (z[0] + 0.3 * z[1:])
            seed, sigma = np.uint64(rng.integers(0, 2**63)), self.noise_sigma
        sc, site = self.scene, self.site
        params = np.array(
            [sc.fine_m, site.resolution_m, site.obstacle_height_m, sc.max_height, sc.outside_max,
             cam.max_range_m, self.fine_step, sigma, self._lut_z0, self._row_stride],
        )  # fmt: skip
        rgb = np.empty((cam.height, cam.width, 3), np.uint8)
        depth = np.empty((cam.height, cam.width), np.float32)
        seg = np.empty((cam.height, cam.width), np.uint8)
        with parallel_chunksize(ROW_CHUNK):  # threads take rows as they free up
            _render_kernel(
                self._rays, rot, np.array([pose.x, pose.y, pose.z]), sc.cells,
                self._cell_bytes, sc.classes, sc.relief, sc.tile_height, sc.tile_tex, sc.levels,
                self._level_cells, params, self._sun, self._b_inf, self._lut_range, self._lut_z,
                seed, gain, rgb, depth, seg,
            )  # fmt: skip
        return Frame(rgb, depth, seg)


# --- top-down map ----------------------------------------------------------------------------

TOPDOWN_COLOURS = {
    "sand": (222, 205, 160),
    "oyster": (112, 92, 72),
    "rock": (92, 98, 104),
    "obstacle": (150, 42, 30),
}


def topdown_image(site: SiteMap, scale: int = 2) -> np.ndarray:
    """RGB uint8 map of the site, north up, ``scale`` pixels per cell, relief hill-shaded.

    Pixel (0, 0) is the north-west corner: ``imshow(img, extent=(0, site.width_m, 0,
    site.height_m))`` puts it in world metres for drawing trajectories on top.
    """
    if not isinstance(scale, int) or not 1 <= scale <= 32:
        raise UivnavError(f"top-down scale must be an integer 1..32, got {scale!r}")
    colours = np.empty(site.classes.shape + (3,), np.float32)
    colours[site.classes == SAND] = TOPDOWN_COLOURS["sand"]
    colours[site.classes == OOI] = TOPDOWN_COLOURS[site.ooi]
    colours[site.classes == OBSTACLE] = TOPDOWN_COLOURS["obstacle"]
    surf = site.surface_grid().astype(np.float64)
    gy, gx = np.gradient(surf, site.resolution_m)
    gy = -gy  # row 0 is north: flip to y-north gradients
    lam = np.maximum(0.0, (-gx * SUN[0] - gy * SUN[1] + SUN[2]) / np.sqrt(gx * gx + gy * gy + 1))
    shade = (0.45 + 0.55 * lam) / (0.45 + 0.55 * SUN[2])
    img = np.clip(colours * np.clip(shade, 0.4, 1.3)[..., None], 0, 255).astype(np.uint8)
    return np.repeat(np.repeat(img, scale, 0), scale, 1)


# --- image files and CLI entry points --------------------------------------------------------


def save_frame(frame: Frame, out_dir: Path, stem: str) -> list[Path]:
    """Write ``rgb/STEM.png``, ``depth/STEM.png`` (16-bit mm) and ``seg/STEM.png`` (8-bit)."""
    paths = []
    depth_mm = np.clip(np.round(frame.depth * 1000.0), 0, 65535).astype(np.uint16)
    for sub, img in (("rgb", frame.rgb), ("depth", depth_mm), ("seg", frame.seg)):
        (out_dir / sub).mkdir(parents=True, exist_ok=True)
        path = out_dir / sub / f"{stem}.png"
        save_png(img, path)
        paths.append(path)
    return paths


SEG_COLOURS = np.array([[40, 40, 40], [0, 200, 0], [220, 30, 30]], np.uint8)


def frame_panel(frame: Frame, max_range_m: float) -> np.ndarray:
    """Side-by-side RGB | depth (near bright, far dark) | seg (grey sand, green OOI, red
    obstacle), for looking at frames."""
    d = 1.0 - np.clip(frame.depth / max_range_m, 0.0, 1.0)
    depth_img = np.repeat((d * 255).astype(np.uint8)[..., None], 3, axis=-1)
    return np.concatenate([frame.rgb, depth_img, SEG_COLOURS[frame.seg]], axis=1)


@dataclass(frozen=True)
class RenderJob:
    """``uivnav render``: frames along a short straight path from the site's start."""

    site: SiteMap
    out: Path
    frames: int = 4
    water: str = DEFAULT_WATER
    seed: int = 0
    camera: CameraConfig = CameraConfig()
    step_m: float = 1.0
    noise: bool = True

    def __post_init__(self) -> None:
        if not 1 <= self.frames <= 10000:
            raise UivnavError(f"frames must be 1..10000, got {self.frames}")
        if not 0.0 <= self.step_m <= 10.0:
            raise UivnavError(f"step_m must be in [0, 10], got {self.step_m}")
        water_type(self.water)


def render_job(job: RenderJob) -> list[Path]:
    """Render ``job.frames`` frames, one every ``step_m`` along the start heading (stopping
    before an obstacle or the site edge), write them with panels and ``topdown.png``."""
    from tqdm import tqdm

    from uivnav.actions import HOLD
    from uivnav.sim.vehicle import VehicleConfig, start_pose, step

    renderer = Renderer(job.site, job.camera, job.water, job.seed)
    rng = np.random.default_rng(job.seed) if job.noise else None
    job.out.mkdir(parents=True, exist_ok=True)
    pose = start_pose(job.site)
    vcfg = VehicleConfig(speed_mps=max(job.step_m, 1e-3), period_s=1.0) if job.step_m else None
    written, track = [], []
    for n in tqdm(range(job.frames), desc="render", unit="frame", disable=job.frames < 20):
        frame = renderer.render(pose, rng)
        written += save_frame(frame, job.out, f"{n:06d}")
        (job.out / "panel").mkdir(exist_ok=True)
        panel_path = job.out / "panel" / f"{n:06d}.png"
        save_png(frame_panel(frame, job.camera.max_range_m), panel_path)
        written.append(panel_path)
        track.append((pose.x, pose.y))
        if vcfg is not None:
            result = step(job.site, pose, HOLD, vcfg)
            if not (result.collided or result.out_of_site):
                pose = result.pose
    scale = max(1, min(4, round(800 / max(job.site.rows, job.site.cols))))
    top = topdown_image(job.site, scale)
    for x, y in track:
        col = int(x / job.site.resolution_m * scale)
        row = int((job.site.height_m - y) / job.site.resolution_m * scale)
        top[max(row - 2, 0) : row + 3, max(col - 2, 0) : col + 3] = (255, 220, 0)
    save_png(top, job.out / "topdown.png")
    written.append(job.out / "topdown.png")
    return written


@dataclass(frozen=True)
class RenderBench:
    """``uivnav bench render``: a fixed sequence over ``grid_world`` at the camera size."""

    frames: int = 300
    warmup: int = 20
    width: int = 160
    height: int = 120
    scenario: str = "grid_world"

    def __post_init__(self) -> None:
        if not 10 <= self.frames <= 100000 or self.warmup < 0:
            raise UivnavError(f"frames must be 10..100000 and warmup ≥ 0, got {self.frames}")


def bench_render(cfg: RenderBench, json_path: Path | None = None) -> dict:
    """Time RGB + depth + seg rendering (with sensor noise) per frame; fps = 1 / median.

    The flight crosses ``grid_world`` west to east between its obstacles, weaving and turning
    its head so the view takes in oyster strips, sand and obstacles. ``cpu_s_per_frame`` is the
    process CPU time per frame (all threads): close to ``threads / render_fps`` on an idle
    machine, lower when other processes share the cores.
    """
    import numba

    from uivnav.sim.scenarios import scenario

    site = scenario(cfg.scenario)
    renderer = Renderer(site, CameraConfig(width=cfg.width, height=cfg.height), seed=0)
    rng = np.random.default_rng(0)
    n = cfg.warmup + cfg.frames
    times = []
    cpu0 = 0.0
    for i in range(n):
        t = i / n
        x = 4.0 + (site.width_m - 8.0) * t
        y = site.height_m / 2.0 + 3.0 * math.sin(4 * math.pi * t)
        z = float(site.surface_height(x, y)) + 5.0
        pose = Pose(x, y, z, 0.5 * math.sin(6 * math.pi * t), 0.0)
        if i == cfg.warmup:
            cpu0 = time.process_time()
        t0 = time.perf_counter()
        renderer.render(pose, rng)
        if i >= cfg.warmup:
            times.append(time.perf_counter() - t0)
    cpu = time.process_time() - cpu0
    result = {
        "render_fps": round(1.0 / float(np.median(times)), 1),
        "mean_fps": round(len(times) / float(np.sum(times)), 1),
        "width": cfg.width,
        "height": cfg.height,
        "frames": cfg.frames,
        "scenario": cfg.scenario,
        "threads": numba.get_num_threads(),
        "cpu_s_per_frame": round(cpu / cfg.frames, 5),
    }
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        write_text(json_path, json.dumps(result, indent=2) + "\n")
    return result
