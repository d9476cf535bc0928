"""The paper's benchmark scenarios as named presets, and a seeded procedural reef generator.

Presets (OysterSim's scenes as the paper describes them, Fig. 4 and 6):
``grid_world`` connected oyster patches with several branches; ``e_shape`` a wide C-shaped reef
with a narrow patch in the middle; ``disconnected_paths`` two large oyster groups across a wide
sand gap; ``branching_corridor`` a corridor with wide and narrow branches on opposite sides;
``rock_reef`` a continuous C of large rocks; ``pool`` the paper's 50 ft tank with an E-shaped
bed of oyster shells (40×20 ft, strokes 1–2 ft wide) and two buckets.

Presets are fixed (no randomness); they are benchmark scenarios only and never training data.
Training and validation sites come from :func:`generate_site` (reefs) and
:func:`generate_tank` (walled test tanks), with different seeds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from uivnav.errors import UivnavError
from uivnav.sim.world import OBSTACLE, OOI, SAND, SiteMap, StartPose

FT = 0.3048


class Canvas:
    """A class grid painted with shapes given in world metres (x east, y north)."""

    def __init__(self, width_m: float, height_m: float, resolution_m: float) -> None:
        self.res = resolution_m
        self.cols = int(round(width_m / resolution_m))
        self.rows = int(round(height_m / resolution_m))
        xs = (np.arange(self.cols) + 0.5) * resolution_m
        ys = (self.rows - 1 - np.arange(self.rows) + 0.5) * resolution_m
        self.x, self.y = np.meshgrid(xs, ys)
        self.ooi = np.zeros((self.rows, self.cols), bool)
        self.obstacle = np.zeros((self.rows, self.cols), bool)

    def rect(self, x0, y0, x1, y1) -> np.ndarray:
        return (self.x >= x0) & (self.x <= x1) & (self.y >= y0) & (self.y <= y1)

    def disc(self, cx, cy, r) -> np.ndarray:
        return (self.x - cx) ** 2 + (self.y - cy) ** 2 <= r * r

    def ellipse(self, cx, cy, rx, ry, angle=0.0) -> np.ndarray:
        c, s = math.cos(angle), math.sin(angle)
        dx, dy = self.x - cx, self.y - cy
        u, v = c * dx + s * dy, -s * dx + c * dy
        return (u / rx) ** 2 + (v / ry) ** 2 <= 1.0

    def polyline(self, pts, width) -> np.ndarray:
        """Cells within ``width/2`` of a polyline through ``pts``."""
        out = np.zeros_like(self.ooi)
        for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:], strict=True):
            dx, dy = x1 - x0, y1 - y0
            t = ((self.x - x0) * dx + (self.y - y0) * dy) / max(dx * dx + dy * dy, 1e-12)
            t = np.clip(t, 0.0, 1.0)
            d2 = (self.x - x0 - t * dx) ** 2 + (self.y - y0 - t * dy) ** 2
            out |= d2 <= (width / 2.0) ** 2
        return out

    def arc(self, cx, cy, r, width, start_deg, end_deg) -> np.ndarray:
        """An annulus sector, angles CCW from east, from ``start_deg`` to ``end_deg``."""
        d = np.hypot(self.x - cx, self.y - cy)
        ang = np.degrees(np.arctan2(self.y - cy, self.x - cx)) % 360.0
        span = (end_deg - start_deg) % 360.0
        inside = ((ang - start_deg) % 360.0) <= span
        return inside & (np.abs(d - r) <= width / 2.0)

    def roughen(self, mask: np.ndarray, rng: np.random.Generator, edge_m: float) -> np.ndarray:
        """Natural, irregular edges: blur the mask and threshold it against smooth noise."""
        sigma = max(edge_m / self.res, 1.0)
        soft = ndimage.gaussian_filter(mask.astype(np.float32), sigma)
        noise = smooth_noise(rng, mask.shape, 2.0 * sigma)
        band = np.clip(4.0 * soft * (1.0 - soft), 0.0, 1.0)  # jitter edges only: no stray specks
        return soft + 0.5 * band * noise > 0.5

    def site(self, name, ooi, start, *, obstacle_height_m=8.0, water_depth_m=12.0, relief=None):
        classes = np.full((self.rows, self.cols), SAND, np.uint8)
        classes[self.ooi] = OOI
        classes[self.obstacle] = OBSTACLE
        return SiteMap(
            name=name,
            classes=classes,
            resolution_m=self.res,
            ooi=ooi,
            obstacle_height_m=obstacle_height_m,
            water_depth_m=water_depth_m,
            start=start,
            relief=relief,
        )


def smooth_noise(rng: np.random.Generator, shape, sigma_cells: float) -> np.ndarray:
    """Gaussian-filtered white noise scaled to unit standard deviation."""
    n = ndimage.gaussian_filter(rng.standard_normal(shape).astype(np.float32), sigma_cells)
    return n / (n.std() + 1e-9)


def _relief(rng: np.random.Generator, shape, res: float, amplitude_m: float) -> np.ndarray:
    """Gentle seabed relief (m, ≥ 0): smooth noise at a ~8 m and a ~2 m scale."""
    big = smooth_noise(rng, shape, 8.0 / res)
    small = smooth_noise(rng, shape, 2.0 / res)
    h = amplitude_m * (0.8 * big + 0.2 * small)
    return (h - h.min()).astype(np.float32)


# --- the paper's scenarios -------------------------------------------------------------------
# Reef sites are 60 m × 40 m at 0.1 m; each preset uses its own fixed seed for edge roughness.


def _grid_world() -> SiteMap:
    rng = np.random.default_rng(101)
    c = Canvas(60.0, 40.0, 0.1)
    reef = np.zeros_like(c.ooi)
    for y in (8.0, 20.0, 32.0):
        reef |= c.rect(6.0, y - 2.0, 54.0, y + 2.0)
    for x in (8.0, 30.0, 52.0):
        reef |= c.rect(x - 2.0, 6.0, x + 2.0, 34.0)
    c.ooi = c.roughen(reef, rng, 0.6)
    for cx, cy, r in ((19.0, 14.0, 1.8), (41.0, 26.0, 1.8), (30.0, 26.5, 1.2), (44.0, 8.0, 1.2)):
        c.obstacle |= c.disc(cx, cy, r)
    return c.site(
        "grid_world",
        "oyster",
        StartPose(3.0, 8.0, 0.0, 5.0),
        relief=_relief(rng, c.ooi.shape, 0.1, 0.4),
    )


def _e_shape() -> SiteMap:
    rng = np.random.default_rng(102)
    c = Canvas(60.0, 40.0, 0.1)
    reef = c.rect(8.0, 5.0, 15.0, 35.0)  # spine
    reef |= c.rect(8.0, 5.0, 52.0, 12.0)  # wide lower arm
    reef |= c.rect(8.0, 28.0, 52.0, 35.0)  # wide upper arm
    reef |= c.rect(15.0, 19.0, 44.0, 21.0)  # narrow middle patch
    c.ooi = c.roughen(reef, rng, 0.6)
    for cx, cy, r in ((32.0, 25.0, 1.6), (36.0, 15.5, 1.4)):
        c.obstacle |= c.disc(cx, cy, r)
    return c.site(
        "e_shape",
        "oyster",
        StartPose(56.0, 8.5, 180.0, 5.0),
        relief=_relief(rng, c.ooi.shape, 0.1, 0.4),
    )


def _disconnected_paths() -> SiteMap:
    rng = np.random.default_rng(103)
    c = Canvas(60.0, 40.0, 0.1)
    reef = c.ellipse(14.0, 20.0, 9.0, 13.0, 0.2) | c.ellipse(46.0, 20.0, 9.0, 13.0, -0.25)
    c.ooi = c.roughen(reef, rng, 1.2)
    for cx, cy, r in ((30.0, 31.0, 1.6), (29.0, 10.0, 1.6)):
        c.obstacle |= c.disc(cx, cy, r)
    return c.site(
        "disconnected_paths",
        "oyster",
        StartPose(6.0, 20.0, 0.0, 5.0),
        relief=_relief(rng, c.ooi.shape, 0.1, 0.5),
    )


def _branching_corridor() -> SiteMap:
    rng = np.random.default_rng(104)
    c = Canvas(60.0, 40.0, 0.1)
    reef = c.rect(4.0, 17.5, 56.0, 22.5)  # main corridor
    reef |= c.polyline([(18.0, 22.0), (22.0, 37.0)], 7.0)  # wide branch, north side
    reef |= c.polyline([(22.0, 18.0), (18.0, 4.0)], 2.0)  # narrow branch, south side
    reef |= c.polyline([(40.0, 22.0), (43.0, 36.0)], 2.0)  # narrow branch, north side
    reef |= c.polyline([(38.0, 18.0), (34.0, 3.0)], 7.0)  # wide branch, south side
    c.ooi = c.roughen(reef, rng, 0.6)
    for cx, cy, r in ((29.0, 30.0, 1.6), (48.0, 10.0, 1.6), (10.0, 8.0, 1.2)):
        c.obstacle |= c.disc(cx, cy, r)
    return c.site(
        "branching_corridor",
        "oyster",
        StartPose(2.5, 20.0, 0.0, 5.0),
        relief=_relief(rng, c.ooi.shape, 0.1, 0.4),
    )


def _rock_reef() -> SiteMap:
    rng = np.random.default_rng(105)
    c = Canvas(60.0, 40.0, 0.1)
    reef = c.arc(30.0, 20.0, 13.0, 6.0, 55.0, 305.0)
    c.ooi = c.roughen(reef, rng, 0.8)
    for cx, cy, r in ((30.0, 20.0, 2.0), (50.0, 33.0, 1.5)):
        c.obstacle |= c.disc(cx, cy, r)
    a = math.radians(55.0)
    start = StartPose(30.0 + 13.0 * math.cos(a) + 3.0, 20.0 + 13.0 * math.sin(a) - 1.0, 150.0, 5.0)
    return c.site("rock_reef", "rock", start, relief=_relief(rng, c.ooi.shape, 0.1, 0.6))


def _pool() -> SiteMap:
    rng = np.random.default_rng(106)
    d = 50.0 * FT  # tank diameter
    c = Canvas(d, d, 0.05)
    r_tank = d / 2.0
    x0, x1 = r_tank - 20.0 * FT, r_tank + 20.0 * FT  # 40 ft long
    y0, y1 = r_tank - 10.0 * FT, r_tank + 10.0 * FT  # 20 ft wide
    bed = c.rect(x0, y0, x0 + 2.0 * FT, y1)  # spine, 2 ft wide
    for y, w in ((y0, 2.0 * FT), ((y0 + y1) / 2.0, 1.0 * FT), (y1, 1.5 * FT)):
        bed |= c.rect(x0, y - w / 2.0, x1, y + w / 2.0)
    c.ooi = c.roughen(bed, rng, 0.08)
    c.obstacle |= ~c.disc(r_tank, r_tank, r_tank - 0.05)  # the tank wall
    for cx, cy in ((r_tank + 5.0 * FT, y0 + 5.0 * FT), (r_tank - 8.0 * FT, y1 - 5.0 * FT)):
        c.obstacle |= c.disc(cx, cy, 0.5 * FT)  # 1 ft buckets
    start = StartPose(x1 + 0.6, y0, 180.0, 1.5)
    # the tank wall (and, as a simplification, the buckets) reach the surface: nothing flies over
    return c.site("pool", "oyster", start, obstacle_height_m=25.0 * FT, water_depth_m=25.0 * FT)


@dataclass(frozen=True)
class Scenario:
    name: str
    ooi: str
    description: str
    build: Callable[[], SiteMap]


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "grid_world", "oyster", "connected oyster patches with several branches", _grid_world
        ),
        Scenario("e_shape", "oyster", "wide C-shaped reef, narrow patch in the middle", _e_shape),
        Scenario(
            "disconnected_paths",
            "oyster",
            "two oyster groups across a sand gap",
            _disconnected_paths,
        ),
        Scenario(
            "branching_corridor",
            "oyster",
            "corridor with wide and narrow branches on opposite sides",
            _branching_corridor,
        ),
        Scenario("rock_reef", "rock", "continuous C-shaped reef of large rocks", _rock_reef),
        Scenario("pool", "oyster", "50 ft tank, E-shaped bed of oyster shells, two buckets", _pool),
    )
}
OYSTER_SCENARIOS = ("grid_world", "e_shape", "disconnected_paths", "branching_corridor")

_cache: dict[str, SiteMap] = {}


def scenario(name: str) -> SiteMap:
    """The named benchmark scenario (built once per process)."""
    if name not in SCENARIOS:
        raise UivnavError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    if name not in _cache:
        _cache[name] = SCENARIOS[name].build()
    return _cache[name]


# --- procedural training sites ---------------------------------------------------------------


def generate_site(
    rng: np.random.Generator,
    ooi: str = "oyster",
    size_m: tuple[float, float] = (40.0, 30.0),
    resolution_m: float = 0.1,
    name: str | None = None,
) -> SiteMap:
    """A random reef: clustered OOI patches of varied size and shape, sand gaps, tall obstacles
    and seabed relief, all drawn from ``rng`` (same generator state → same site)."""
    w, h = size_m
    if w < 8 or h < 8:
        raise UivnavError(f"generated sites need at least 8 m × 8 m, got {w} × {h}")
    c = Canvas(w, h, resolution_m)
    c.ooi = c.roughen(_random_reef(c, rng, w, h), rng, rng.uniform(0.3, 1.2))
    for _ in range(int(rng.integers(0, 5))):
        ox, oy = rng.uniform(0, w), rng.uniform(0, h)
        if rng.random() < 0.7:
            c.obstacle |= c.disc(ox, oy, rng.uniform(0.8, 2.5))
        else:
            ax, ay = rng.uniform(0.8, 3.0), rng.uniform(0.8, 3.0)
            c.obstacle |= c.rect(ox - ax, oy - ay, ox + ax, oy + ay)
    relief = _relief(rng, c.ooi.shape, resolution_m, rng.uniform(0.0, 0.8))
    start = _free_start(c, rng, w, h)
    water = float(rng.uniform(8.0, 25.0))
    return c.site(
        name or f"gen_{int(rng.integers(1 << 30)):09d}",
        ooi,
        start,
        obstacle_height_m=float(rng.uniform(6.0, 10.0)),
        water_depth_m=max(water, float(relief.max()) + 7.0),
        relief=relief,
    )


def generate_tank(
    rng: np.random.Generator,
    ooi: str = "oyster",
    resolution_m: float = 0.1,
    name: str | None = None,
) -> SiteMap:
    """A random walled test tank, the kind of place a vehicle is first flown (the paper's pool):
    round (60%) or rectangular, 12–30 m across, its walls and a few bucket-sized obstacles
    reaching the surface of 4–10 m of water, a bed of OOI patches and strips (a reef drawn at
    tank scale) on its floor. The site is the tank's bounding box: every way out is a wall."""
    round_tank = rng.random() < 0.6
    w = float(rng.uniform(12.0, 30.0))
    h = w if round_tank else float(rng.uniform(12.0, 30.0))
    c = Canvas(w, h, resolution_m)
    wall = 0.1
    if round_tank:
        inside = c.disc(w / 2.0, h / 2.0, w / 2.0 - wall)
    else:
        inside = c.rect(wall, wall, w - wall, h - wall)
    reef = _random_reef(c, rng, w, h, scale=min(w, h) / 40.0)
    c.ooi = c.roughen(reef, rng, rng.uniform(0.05, 0.3)) & inside
    walls = ~inside
    walls[[0, -1], :] = walls[:, [0, -1]] = True  # closed at any resolution
    c.ooi &= ~walls
    c.obstacle |= walls
    for _ in range(int(rng.integers(0, 4))):
        ox, oy = rng.uniform(0.2 * w, 0.8 * w), rng.uniform(0.2 * h, 0.8 * h)
        c.obstacle |= c.disc(ox, oy, rng.uniform(0.15, 0.5))
    relief = _relief(rng, c.ooi.shape, resolution_m, rng.uniform(0.0, 0.15))
    start = replace(_free_start(c, rng, w, h, keep=walls), altitude_m=float(rng.uniform(1.5, 5.0)))
    depth = max(float(rng.uniform(4.0, 10.0)), start.altitude_m + float(relief.max()) + 1.5)
    return c.site(
        name or f"tank_{int(rng.integers(1 << 30)):09d}",
        ooi,
        start,
        obstacle_height_m=depth,  # walls reach the surface: nothing flies over them
        water_depth_m=depth,
        relief=relief,
    )


def _random_reef(
    c: Canvas, rng: np.random.Generator, w: float, h: float, scale: float = 1.0
) -> np.ndarray:
    """2–6 OOI shapes (blobs, strips, arcs, clusters of discs), their sizes times ``scale``."""
    reef = np.zeros_like(c.ooi)
    for _ in range(int(rng.integers(2, 7))):
        kind = rng.choice(["blob", "strip", "arc", "cluster"])
        cx, cy = rng.uniform(0.1 * w, 0.9 * w), rng.uniform(0.1 * h, 0.9 * h)
        if kind == "blob":
            reef |= c.ellipse(
                cx, cy, rng.uniform(2, 9) * scale, rng.uniform(2, 7) * scale,
                rng.uniform(0, math.pi),
            )  # fmt: skip
        elif kind == "strip":
            pts = [(cx, cy)]
            heading = rng.uniform(0, 2 * math.pi)
            for _ in range(int(rng.integers(1, 4))):
                heading += rng.normal(0, 0.8)
                seg = rng.uniform(5, 18) * scale
                pts.append(
                    (pts[-1][0] + seg * math.cos(heading), pts[-1][1] + seg * math.sin(heading))
                )
            reef |= c.polyline(pts, rng.uniform(1.5, 7.0) * scale)
        elif kind == "arc":
            start = rng.uniform(0, 360)
            reef |= c.arc(
                cx, cy, rng.uniform(5, 12) * scale, rng.uniform(2, 6) * scale, start,
                start + rng.uniform(90, 300),
            )  # fmt: skip
        else:
            for _ in range(int(rng.integers(3, 9))):
                reef |= c.disc(
                    cx + rng.normal(0, 4) * scale, cy + rng.normal(0, 4) * scale,
                    rng.uniform(0.8, 2.5) * scale,
                )  # fmt: skip
    return reef


def _free_start(
    c: Canvas, rng: np.random.Generator, w: float, h: float, keep: np.ndarray | None = None
) -> StartPose:
    """A start at least 3 m from obstacles and 3 m inside the boundary. If there is none the
    obstacles are cleared (all but ``keep``, e.g. a tank's walls) and the start is the middle."""
    clearance = ndimage.distance_transform_edt(~c.obstacle) * c.res
    margin = min(3.0, 0.25 * min(w, h))
    ok = (
        (clearance > 3.0)
        & (c.x > margin)
        & (c.x < w - margin)
        & (c.y > margin)
        & (c.y < h - margin)
    )
    rows, cols = np.nonzero(ok)
    if rows.size == 0:
        c.obstacle[:] = False if keep is None else keep
        return StartPose(w / 2.0, h / 2.0, float(rng.uniform(0, 360)), 5.0)
    i = int(rng.integers(rows.size))
    return StartPose(
        float(c.x[rows[i], cols[i]]),
        float(c.y[rows[i], cols[i]]),
        float(rng.uniform(0.0, 360.0)),
        float(rng.uniform(4.0, 6.0)),
    )
