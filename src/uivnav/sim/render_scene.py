"""Render scene: a :class:`~uivnav.sim.world.SiteMap` and a seed → the grids the kernel marches.

:func:`build_scene` turns the site into a fine height grid (≈5 cm: seabed relief, sand
ripples, oyster shells or boulders inside OOI cells) with albedo and shading textures packed in
one cell grid (:data:`CELL_DTYPE`), a periodic sand tile for the seabed off the site, and a
max-height pyramid (:data:`LEVEL_CELLS`) that lets the kernel (:mod:`uivnav.sim.render_kernel`)
skip whole blocks a ray passes above. Obstacles are vertical-walled blocks
``obstacle_height_m`` tall on their site cells. :func:`topdown_image` is the same site seen
from above, for maps. No numba here: scenes and maps build without compiling the kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from uivnav.errors import UivnavError
from uivnav.sim.world import OBSTACLE, OOI, OOI_RELIEF_M, SAND, SiteMap

FINE_M = 0.05  # target size of a render-grid cell (m)
LEVEL_CELLS = (2, 8, 32, 128)  # block sizes (fine cells) of the max-height pyramid (× 4 each)
ENVELOPE_MARGIN_M = 0.01  # slack on the max grids
SAND_TILE = 256  # periodic sand texture tile (fine cells)
SUN = np.array([0.35, 0.25, 0.90]) / np.linalg.norm([0.35, 0.25, 0.90])  # towards the sun
AMBIENT = 0.35
SHADE_SCALE = 1.25  # shading is stored as uint8 · SHADE_SCALE / 255
CELL_DTYPE = np.dtype([("h", np.float32), ("rgba", np.uint8, (4,))])  # a render-grid cell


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


def _shading(
    height: np.ndarray, cell_m: float, periodic: bool, sun: np.ndarray = SUN, ambient=AMBIENT
) -> np.ndarray:
    """Lambert shading (1 on flat ground) times a cheap crevice occlusion term; ``sun`` (unit
    vector towards the sun) and ``ambient`` default to the renderer's fixed ones."""
    if periodic:
        gy = (np.roll(height, -1, 0) - np.roll(height, 1, 0)) / (2 * cell_m)
        gx = (np.roll(height, -1, 1) - np.roll(height, 1, 1)) / (2 * cell_m)
    else:
        gy, gx = np.gradient(height, cell_m)
    norm = np.sqrt(gx * gx + gy * gy + 1.0)
    lam = np.maximum(0.0, (-gx * sun[0] - gy * sun[1] + sun[2]) / norm)
    shade = (ambient + (1 - ambient) * lam) / (ambient + (1 - ambient) * sun[2])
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


# --- domain randomization (Tobin et al. 2017) -----------------------------------------------

# luminance ranges (mean albedo) of the randomized materials: from dark mud to a bright pool
# floor, dark to bleached shells, and pillars of any colour
DR_LUMINANCE = {SAND: (0.05, 0.95), OOI: (0.03, 0.85), OBSTACLE: (0.03, 0.90)}
DR_CLASS_NAMES = {SAND: "sand", OOI: "ooi", OBSTACLE: "obst"}


def _random_colour(rng: np.random.Generator, lum: tuple[float, float]) -> np.ndarray:
    """An albedo colour: luminance uniform in √ between ``lum`` and a random tint (≤ 0.4)."""
    level = rng.uniform(math.sqrt(lum[0]), math.sqrt(lum[1])) ** 2
    tint = rng.normal(size=3)
    tint -= tint.mean()
    tint *= rng.uniform(0.0, 0.4) / (np.abs(tint).max() + 1e-9)
    return level * (1.0 + tint)


def draw_scene_randomization(rng: np.random.Generator) -> dict[str, float]:
    """Parameters of one randomized scene (albedo, texture, sun, caustics, lamps), all drawn
    from ``rng``; :func:`randomize_scene` applies them. Keys become ``dr_*`` frames.csv columns."""
    out: dict[str, float] = {}
    sand = _random_colour(rng, DR_LUMINANCE[SAND])
    for cls, name in DR_CLASS_NAMES.items():
        colour = sand
        if cls != SAND:  # OOI and obstacles stay visible: darker or paler than the sand
            lo, hi = DR_LUMINANCE[cls]
            dark, pale = rng.uniform(0.15, 0.6), rng.uniform(1.6, 3.5)
            paler = rng.random() < 0.5 and sand.mean() * 1.6 <= hi  # room for a paler one
            if not paler and sand.mean() * 0.6 < lo:  # no room for a darker one
                paler = True
            lum = float(np.clip(sand.mean() * (pale if paler else dark), lo, hi))
            colour = _random_colour(rng, (lum, lum))
        for c, v in zip("rgb", colour, strict=True):
            out[f"{name}_{c}"] = float(v)
        out[f"{name}_contrast"] = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    out["blotch_scale_m"] = float(np.exp(rng.uniform(np.log(0.1), np.log(3.0))))
    out["blotch_amp"] = float(rng.uniform(0.0, 0.5))
    out["sun_elev_deg"] = float(rng.uniform(25.0, 90.0))
    out["sun_azim_deg"] = float(rng.uniform(0.0, 360.0))
    out["ambient"] = float(rng.uniform(0.15, 0.8))
    out["caustics"] = float(rng.uniform(0.2, 0.9) if rng.random() < 0.5 else 0.0)
    out["caustic_scale_m"] = float(rng.uniform(0.2, 1.0))
    out["lamps"] = float(rng.integers(0, 5) if rng.random() < 0.4 else 0)
    out["lamp_gain"] = float(rng.uniform(0.5, 3.0))
    out["texture_seed"] = int(rng.integers(1 << 31))  # exact in frames.csv
    return out


def randomize_scene(scene: Scene, params: dict[str, float]) -> tuple[np.ndarray, float]:
    """Recolour and relight ``scene`` in place with :func:`draw_scene_randomization`'s ``params``.

    Each class's albedo becomes its drawn colour times its own texture raised to the drawn
    contrast, times large blotches; the top-surface shading is recomputed for the drawn sun and
    ambient light, with caustics and lamp pools of light. Returns the sun vector (for the
    kernel's wall lighting) and the linear gain that undoes the shading's storage scaling."""
    rng = np.random.default_rng(int(params["texture_seed"]))
    f = scene.fine_m
    k = max(1, round(scene.site.resolution_m / f))
    inner = scene.cells[1:-1, 1:-1]
    height = inner["h"].astype(np.float32)
    albedo = inner["rgba"][..., :3].astype(np.float32) / 255.0
    cls_f = np.repeat(np.repeat(scene.classes, k, 0), k, 1)[: height.shape[0], : height.shape[1]]
    blotch = 1.0 + params["blotch_amp"] * np.tanh(
        _smooth_noise(rng, height.shape, params["blotch_scale_m"] / f)
    )
    tile_albedo = scene.tile_tex[..., :3].astype(np.float32) / 255.0

    def recolour(alb: np.ndarray, name: str, ref: np.ndarray) -> np.ndarray:
        mean = ref.reshape(-1, 3).mean(0) + 1e-4
        target = np.array([params[f"{name}_{c}"] for c in "rgb"], np.float32)
        rel = np.clip(alb / mean, 1e-3, None) ** params[f"{name}_contrast"]
        return target * rel

    for cls, name in DR_CLASS_NAMES.items():
        sel = cls_f == cls
        if sel.any():
            albedo[sel] = recolour(albedo[sel], name, albedo[sel]) * blotch[sel, None]
    tile_albedo = recolour(tile_albedo, "sand", tile_albedo)
    elev, azim = math.radians(params["sun_elev_deg"]), math.radians(params["sun_azim_deg"])
    sun = np.array([math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim),
                    math.sin(elev)])  # fmt: skip
    amb = params["ambient"]
    shade = _shading(height, f, periodic=False, sun=sun, ambient=amb)
    tile_shade = _shading(scene.tile_height, f, periodic=True, sun=sun, ambient=amb)
    light = np.ones(height.shape, np.float32)
    if params["caustics"] > 0:
        ridges = np.zeros(height.shape, np.float32)
        for _ in range(2):
            n = _smooth_noise(rng, height.shape, params["caustic_scale_m"] / f / 3.0)
            ridges += np.clip(1.0 - 3.0 * np.abs(n), 0.0, 1.0) ** 2
        light *= 1.0 + params["caustics"] * (ridges - ridges.mean())
    if params["lamps"] > 0:
        jj, ii = np.mgrid[0 : height.shape[0], 0 : height.shape[1]].astype(np.float32) * f
        for _ in range(int(params["lamps"])):
            cy, cx = rng.uniform(0, height.shape[0] * f), rng.uniform(0, height.shape[1] * f)
            rad = rng.uniform(2.0, 8.0)
            light += params["lamp_gain"] * np.exp(-((jj - cy) ** 2 + (ii - cx) ** 2) / rad**2)
    shade = shade * np.clip(light, 0.2, None)
    # stored shading is capped at SHADE_SCALE: scale it down and hand the factor to the camera
    gain = max(1.0, float(np.percentile(shade, 99.5)) / (0.95 * SHADE_SCALE))
    rgba = _rgba8(np.clip(albedo, 0.0, 1.0), np.clip(shade / gain, 0.0, SHADE_SCALE))
    scene.cells["rgba"][...] = np.pad(rgba, ((1, 1), (1, 1), (0, 0)), "edge")
    scene.tile_tex[...] = _rgba8(
        np.clip(tile_albedo, 0.0, 1.0), np.clip(tile_shade / gain, 0.0, SHADE_SCALE)
    )
    return sun, gain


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
