"""Site maps: the YAML + PNG survey-site format of DESIGN.md (load, validate, save).

A site is a grid of class cells (0 sand, 1 OOI, 2 obstacle; row 0 is the north edge) at
``resolution_m`` metres a cell, an optional seabed relief, and a start pose. World frame: x east,
y north, z up, origin at the south-west corner, z = 0 at the lowest seabed point.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from uivnav.errors import UivnavError
from uivnav.files import save_png, write_text

SAND, OOI, OBSTACLE = 0, 1, 2
CLASS_COLOURS = {SAND: (0, 0, 0), OOI: (0, 255, 0), OBSTACLE: (255, 0, 0)}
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
        if not (isinstance(self.resolution_m, (int, float)) and self.resolution_m > 0):
            raise UivnavError(
                f"site {self.name!r}: resolution_m must be positive, got {self.resolution_m!r}"
            )
        if self.ooi not in OOI_KINDS:
            raise UivnavError(
                f"site {self.name!r}: ooi must be one of {OOI_KINDS}, got {self.ooi!r}"
            )
        if self.obstacle_height_m <= 0:
            raise UivnavError(
                f"site {self.name!r}: obstacle_height_m must be positive, "
                f"got {self.obstacle_height_m}"
            )
        if self.water_depth_m <= 0:
            raise UivnavError(
                f"site {self.name!r}: water_depth_m must be positive, got {self.water_depth_m}"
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

    def inside(self, x: float, y: float) -> bool:
        """Whether (x, y) lies inside the site's rectangle."""
        return 0.0 <= x < self.width_m and 0.0 <= y < self.height_m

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
        """Class id of the cell under world points (arrays allowed)."""
        return self.classes[self.cell(x, y)]

    def surface_height(self, x, y):
        """Height (m) of what a vehicle can hit: seabed relief, OOI envelope or obstacle top."""
        return self.surface_grid()[self.cell(x, y)]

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
        if not self.inside(s.x_m, s.y_m):
            raise UivnavError(
                f"site {self.name!r}: start ({s.x_m}, {s.y_m}) is outside the site "
                f"(0..{self.width_m:g} m × 0..{self.height_m:g} m)"
            )
        if self.class_at(s.x_m, s.y_m) == OBSTACLE:
            raise UivnavError(f"site {self.name!r}: start ({s.x_m}, {s.y_m}) is inside an obstacle")
        if s.altitude_m <= 0:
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


# --- file format -----------------------------------------------------------------------------


def classes_to_rgb(classes: np.ndarray) -> np.ndarray:
    """Class grid → the class-map PNG colours of DESIGN.md."""
    rgb = np.zeros(classes.shape + (3,), np.uint8)
    for cls, colour in CLASS_COLOURS.items():
        rgb[classes == cls] = colour
    return rgb


def rgb_to_classes(rgb: np.ndarray, source: str) -> np.ndarray:
    """Class-map PNG colours → class grid; any other colour names its first pixel."""
    classes = np.full(rgb.shape[:2], 255, np.uint8)
    for cls, colour in CLASS_COLOURS.items():
        classes[np.all(rgb == colour, axis=-1)] = cls
    bad = classes == 255
    if bad.any():
        r, c = np.argwhere(bad)[0]
        colour = tuple(int(v) for v in rgb[r, c])
        raise UivnavError(
            f"{source}: pixel (row {r}, col {c}) has colour {colour}; allowed are black (0,0,0) "
            "sand, green (0,255,0) OOI, red (255,0,0) obstacle"
        )
    return classes


def _read_png(path: Path, what: str) -> Image.Image:
    if not path.is_file():
        raise UivnavError(f"{what} {path} does not exist")
    try:
        img = Image.open(path)
        img.load()
    except (UnidentifiedImageError, OSError) as exc:
        raise UivnavError(f"{what} {path} is not a readable PNG ({exc})") from None
    return img


def load_site(path: str | Path) -> SiteMap:
    """Load and validate a site-map YAML file (and the PNGs it names, relative to it)."""
    path = Path(path)
    if not path.is_file():
        raise UivnavError(f"site map {path} does not exist")
    try:
        doc = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise UivnavError(
            f"site map {path} is not valid YAML ({str(exc).splitlines()[0]})"
        ) from None
    if not isinstance(doc, dict):
        raise UivnavError(f"site map {path} must be a YAML mapping")
    for key in ("name", "class_map", "resolution_m"):
        if key not in doc:
            raise UivnavError(f"site map {path} lacks the key {key!r}")
    res = doc["resolution_m"]
    if not isinstance(res, (int, float)) or res <= 0:
        raise UivnavError(f"site map {path}: resolution_m must be positive, got {res!r}")
    img = _read_png(path.parent / str(doc["class_map"]), "class map")
    classes = rgb_to_classes(np.asarray(img.convert("RGB")), str(path.parent / doc["class_map"]))
    relief = None
    if doc.get("height_map"):
        himg = _read_png(path.parent / str(doc["height_map"]), "height map")
        arr = np.asarray(himg)
        if arr.dtype != np.uint16 and himg.mode not in ("I;16", "I"):
            raise UivnavError(f"height map {doc['height_map']} must be a 16-bit PNG in millimetres")
        relief = arr.astype(np.float32) / 1000.0
    start = doc.get("start") or {}
    try:
        start_pose = StartPose(
            float(start.get("x_m", 1.0)),
            float(start.get("y_m", 1.0)),
            float(start.get("heading_deg", 0.0)),
            float(start.get("altitude_m", 5.0)),
        )
    except (TypeError, ValueError, AttributeError):
        raise UivnavError(f"site map {path}: start must hold numbers, got {start!r}") from None
    heights = {}
    for key, default in (("obstacle_height_m", 8.0), ("water_depth_m", 12.0)):
        try:
            heights[key] = float(doc.get(key, default))
        except (TypeError, ValueError):
            raise UivnavError(
                f"site map {path}: {key} must be a number, got {doc[key]!r}"
            ) from None
    return SiteMap(
        name=str(doc["name"]),
        classes=classes,
        resolution_m=float(res),
        ooi=str(doc.get("ooi", "oyster")),
        start=start_pose,
        relief=relief,
        **heights,
    )


def save_site(site: SiteMap, path: str | Path) -> Path:
    """Write ``NAME.yaml`` + ``NAME.png`` (+ ``NAME_height.png``) and return the YAML path."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml"):
        path = path / f"{site.name}.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    save_png(classes_to_rgb(site.classes), path.parent / f"{stem}.png")
    height_name = None
    if np.any(site.relief != 0):
        height_name = f"{stem}_height.png"
        mm = np.clip(np.round(site.relief * 1000.0), 0, 65535).astype(np.uint16)
        save_png(mm, path.parent / height_name)
    s = site.start
    doc = {
        "name": site.name,
        "class_map": f"{stem}.png",
        "resolution_m": float(site.resolution_m),
        "ooi": site.ooi,
        "obstacle_height_m": float(site.obstacle_height_m),
        "water_depth_m": float(site.water_depth_m),
        "start": {
            "x_m": float(s.x_m),
            "y_m": float(s.y_m),
            "heading_deg": float(s.heading_deg),
            "altitude_m": float(s.altitude_m),
        },
        "height_map": height_name,
    }
    return write_text(path, yaml.safe_dump(doc, sort_keys=False))
