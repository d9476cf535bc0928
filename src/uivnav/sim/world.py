"""Site maps: a survey site built from its YAML + PNG file (docs/design.md), validated.

A site is a grid of class cells (0 sand, 1 OOI, 2 obstacle; row 0 is the north edge) at
``resolution_m`` metres a cell, an optional seabed relief, and a start pose. World frame: x east,
y north, z up, origin at the south-west corner, z = 0 at the lowest seabed point.
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError
from uivnav.io.sitemap import (
    CLASS_COLOURS,
    OBSTACLE,
    OOI,
    SAND,
    SiteRecord,
    classes_to_rgb,
    read_site_map,
    rgb_to_classes,
    write_site_map,
)

__all__ = [
    "CLASS_COLOURS",
    "OBSTACLE",
    "OOI",
    "OOI_KINDS",
    "OOI_RELIEF_M",
    "SAND",
    "SiteMap",
    "StartPose",
    "classes_to_rgb",
    "load_site",
    "rgb_to_classes",
    "save_site",
]

OOI_KINDS = ("oyster", "rock")
# Height of the OOI relief envelope above the seabed (m): collisions count it, the renderer
# draws detail below it.
OOI_RELIEF_M = {"oyster": 0.25, "rock": 0.9}


@dataclass(frozen=True)
class StartPose:
    """Where a survey begins: position (m), heading (deg, CCW from east), altitude (m)."""

    x_m: float
    y_m: float
    heading_deg: float = 0.0
    altitude_m: float = 5.0


@dataclass
class SiteMap:
    """A survey site: class grid, relief and start pose. Arrays are indexed ``[row, col]``."""

    name: str
    classes: np.ndarray
    resolution_m: float
    ooi: str = "oyster"
    obstacle_height_m: float = 8.0
    water_depth_m: float = 12.0
    start: StartPose = field(default_factory=lambda: StartPose(1.0, 1.0))
    relief: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.classes = np.ascontiguousarray(self.classes, dtype=np.uint8)
        if self.classes.ndim != 2 or min(self.classes.shape) < 2:
            raise UivnavError(
                f"site {self.name!r}: class map must be 2-D, got {self.classes.shape}"
            )
        for key in ("resolution_m", "obstacle_height_m", "water_depth_m"):
            value = getattr(self, key)
            if not _positive(value):
                raise UivnavError(
                    f"site {self.name!r}: {key} must be positive (and finite), got {value!r}"
                )
        if self.ooi not in OOI_KINDS:
            raise UivnavError(
                f"site {self.name!r}: ooi must be one of {OOI_KINDS}, got {self.ooi!r}"
            )
        bad = self.classes > OBSTACLE
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise UivnavError(
                f"site {self.name!r}: class id {self.classes[r, c]} at row {r}, col {c}"
            )
        if self.relief is None:
            self.relief = np.zeros(self.classes.shape, np.float32)
        self.relief = np.ascontiguousarray(self.relief, dtype=np.float32)
        if self.relief.shape != self.classes.shape:
            raise UivnavError(
                f"site {self.name!r}: height map shape {self.relief.shape} differs from class map "
                f"shape {self.classes.shape}"
            )
        if not np.isfinite(self.relief).all():
            raise UivnavError(f"site {self.name!r}: the height map holds NaN or infinite values")
        self._check_start()

    # --- geometry --------------------------------------------------------------------------
    @property
    def rows(self) -> int:
        return self.classes.shape[0]

    @property
    def cols(self) -> int:
        return self.classes.shape[1]

    @property
    def width_m(self) -> float:
        return self.cols * self.resolution_m

    @property
    def height_m(self) -> float:
        return self.rows * self.resolution_m

    def inside(self, x, y):
        """Whether (x, y) lies inside the site's rectangle (arrays allowed)."""
        x, y = np.asarray(x), np.asarray(y)
        return (0.0 <= x) & (x < self.width_m) & (0.0 <= y) & (y < self.height_m)

    def distance_outside(self, x, y):
        """Horizontal distance (m) from (x, y) to the site's rectangle; 0 inside."""
        dx = np.maximum(np.maximum(-np.asarray(x, float), np.asarray(x, float) - self.width_m), 0)
        dy = np.maximum(np.maximum(-np.asarray(y, float), np.asarray(y, float) - self.height_m), 0)
        return np.hypot(dx, dy)

    def cell(self, x, y):
        """Grid (row, col) of world points, clipped to the grid; works on arrays."""
        col = np.clip(np.floor(np.asarray(x) / self.resolution_m).astype(int), 0, self.cols - 1)
        row = np.clip(
            self.rows - 1 - np.floor(np.asarray(y) / self.resolution_m).astype(int),
            0,
            self.rows - 1,
        )
        return row, col

    def class_at(self, x, y):
        """Class id under world points (arrays allowed); beyond the map the world is sand."""
        return np.where(self.inside(x, y), self.classes[self.cell(x, y)], SAND).astype(np.uint8)

    def surface_height(self, x, y):
        """Height (m) of what a vehicle can hit: seabed relief, OOI envelope or obstacle top.

        Beyond the map the seabed is plain sand at the relief of the nearest edge cell, as the
        renderer draws it (docs/design.md, survey protocol)."""
        cell = self.cell(x, y)
        return np.where(self.inside(x, y), self.surface_grid()[cell], self.relief[cell])

    def surface_grid(self) -> np.ndarray:
        """Per-cell collision height (m); cached because it never changes."""
        grid = getattr(self, "_surface", None)
        if grid is None:
            grid = self.relief.copy()
            grid[self.classes == OOI] += OOI_RELIEF_M[self.ooi]
            grid[self.classes == OBSTACLE] += self.obstacle_height_m
            self._surface = grid
        return grid

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (per column) and y (per row) of the cell centres."""
        xs = (np.arange(self.cols) + 0.5) * self.resolution_m
        ys = (self.rows - 1 - np.arange(self.rows) + 0.5) * self.resolution_m
        return xs, ys

    def area_share(self, cls: int) -> float:
        """Share of the site's non-obstacle area that has class ``cls``."""
        free = self.classes != OBSTACLE
        return float((self.classes[free] == cls).mean()) if free.any() else 0.0

    def _check_start(self) -> None:
        s = self.start
        for key, value in zip(("x_m", "y_m", "heading_deg", "altitude_m"), astuple(s), strict=True):
            if not _finite(value):
                raise UivnavError(f"site {self.name!r}: start {key} must be finite, got {value!r}")
        if not self.inside(s.x_m, s.y_m):
            raise UivnavError(
                f"site {self.name!r}: start ({s.x_m}, {s.y_m}) is outside the site "
                f"(0..{self.width_m:g} m × 0..{self.height_m:g} m)"
            )
        if self.class_at(s.x_m, s.y_m) == OBSTACLE:
            raise UivnavError(f"site {self.name!r}: start ({s.x_m}, {s.y_m}) is inside an obstacle")
        if not s.altitude_m > 0:
            raise UivnavError(
                f"site {self.name!r}: start altitude must be positive, got {s.altitude_m}"
            )
        z = float(self.relief[self.cell(s.x_m, s.y_m)]) + s.altitude_m
        if z >= self.water_depth_m:
            raise UivnavError(
                f"site {self.name!r}: start altitude {s.altitude_m} m is above the surface "
                f"(water depth {self.water_depth_m} m)"
            )

    def with_start(self, start: StartPose) -> SiteMap:
        """A copy of this site with another start pose (validated)."""
        return replace(self, start=start)

    def start_pose_z(self) -> float:
        """World z of the start pose."""
        return float(self.relief[self.cell(self.start.x_m, self.start.y_m)]) + self.start.altitude_m


# --- file format (uivnav.io.sitemap) --------------------------------------------------------


def _finite(value) -> bool:
    return (
        isinstance(value, int | float | np.number)
        and not isinstance(value, bool)
        and (math.isfinite(value))
    )


def _positive(value) -> bool:
    return _finite(value) and value > 0


def load_site(path: str | Path) -> SiteMap:
    """Load and validate a site-map YAML file (and the PNGs it names, relative to it)."""
    record = read_site_map(path)
    return SiteMap(**{**vars(record), "start": StartPose(*record.start)})


def save_site(site: SiteMap, path: str | Path) -> Path:
    """Write ``NAME.yaml`` + ``NAME.png`` (+ ``NAME_height.png``) and return the YAML path."""
    values = {f.name: getattr(site, f.name) for f in fields(SiteRecord)}
    return write_site_map(SiteRecord(**{**values, "start": astuple(site.start)}), path)
