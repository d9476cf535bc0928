"""Render kernel: one ray per pixel marched through a :class:`~uivnav.sim.render_scene.Scene`
(numba, parallel over image rows).

The march skips whole blocks of the scene's max-height pyramid the ray passes above (block to
block like a grid DDA, so a step's cost does not wait on the last one's arithmetic), then steps
one fine cell at a time near the surface and refines the hit by a bisection and a secant step
(wall hits are computed exactly on the cell boundary). Each hit is textured, lit and put
through the attenuation look-up tables of :class:`uivnav.sim.render.Renderer`; sensor noise is
a per-pixel hash of the frame's seed, so a frame does not depend on the thread count.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from uivnav.sim.render_scene import AMBIENT, CELL_DTYPE, SHADE_SCALE
from uivnav.sim.world import OBSTACLE, SAND

OUTSIDE_STEP = 4.0  # off-site sand is smooth: march it in coarser steps
WALL_SEAM_M = 1.2  # spacing of the horizontal seams drawn on obstacle walls
FADE_FRACTION = 0.25  # share of the range that fades into the veiling light
LUT_STEP_M = 0.005  # resolution of the attenuation look-up tables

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
