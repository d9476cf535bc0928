"""Site-map files (docs/design.md): a YAML file naming a class-map PNG and an optional height map.

The class map is an RGB PNG, one pixel a cell, row 0 the north edge; black (0,0,0) is sand, green
(0,255,0) OOI, red (255,0,0) obstacle, and any other colour is an error naming its first pixel.
The height map is a 16-bit greyscale PNG of seabed relief in millimetres. This module reads and
writes the files as a plain :class:`SiteRecord`; :mod:`uivnav.sim.world` builds (and checks the
geometry of) a site from it. Every number must be finite: YAML's ``.nan`` and ``.inf`` are
refused; a number YAML 1.1 reads as a string (``1e-1``: no dot) is taken as the number it spells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from uivnav.errors import UivnavError
from uivnav.files import save_png, write_text
from uivnav.io.images import MM, decode_png

SAND, OOI, OBSTACLE = 0, 1, 2
CLASS_COLOURS = {SAND: (0, 0, 0), OOI: (0, 255, 0), OBSTACLE: (255, 0, 0)}
START_KEYS = ("x_m", "y_m", "heading_deg", "altitude_m")
DEFAULTS = {"obstacle_height_m": 8.0, "water_depth_m": 12.0}
START_DEFAULTS = {"x_m": 1.0, "y_m": 1.0, "heading_deg": 0.0, "altitude_m": 5.0}


@dataclass(frozen=True)
class SiteRecord:
    """What a site-map file holds: class ids ``uint8 [row, col]``, relief (m) or None, the start
    pose ``(x_m, y_m, heading_deg, altitude_m)`` and the scalar fields."""

    name: str
    classes: np.ndarray
    resolution_m: float
    ooi: str = "oyster"
    obstacle_height_m: float = DEFAULTS["obstacle_height_m"]
    water_depth_m: float = DEFAULTS["water_depth_m"]
    start: tuple[float, float, float, float] = tuple(START_DEFAULTS.values())
    relief: np.ndarray | None = None


def classes_to_rgb(classes: np.ndarray) -> np.ndarray:
    """Class grid → the class-map PNG colours."""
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


def number(value, what: str) -> float:
    """A finite number from YAML: an int or float, or a string spelling one (``"1e-1"``)."""
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise UivnavError(f"{what} must be a number, got {value!r}")
    try:
        out = float(value)
    except (ValueError, OverflowError):
        raise UivnavError(f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise UivnavError(f"{what} must be a finite number, got {value!r}")
    return out


def _read_classes(path: Path) -> np.ndarray:
    img = decode_png(path, "class map")
    try:
        rgb = np.asarray(img.convert("RGB"))
    except (ValueError, OSError) as exc:
        raise UivnavError(f"class map {path} is not an RGB image ({exc})") from None
    return rgb_to_classes(rgb, str(path))


def _read_relief(path: Path) -> np.ndarray:
    img = decode_png(path, "height map")
    arr = np.asarray(img)
    if img.mode not in ("I;16", "I;16B", "I;16L", "I") or arr.ndim != 2:
        raise UivnavError(f"height map {path} must be a 16-bit PNG in millimetres")
    if arr.min(initial=0) < 0 or arr.max(initial=0) > 65535:
        raise UivnavError(f"height map {path} holds values outside 0..65535 mm")
    return arr.astype(np.float32) / MM


def read_site_map(path: str | Path) -> SiteRecord:
    """Read a site-map YAML file and the PNGs it names (relative to it)."""
    path = Path(path)
    if not path.is_file():
        raise UivnavError(f"site map {path} does not exist")
    try:
        doc = yaml.safe_load(path.read_bytes())
    except yaml.YAMLError as exc:
        raise UivnavError(
            f"site map {path} is not valid YAML ({str(exc).splitlines()[0]})"
        ) from None
    except (OSError, RecursionError) as exc:
        raise UivnavError(f"cannot read site map {path} ({type(exc).__name__})") from None
    if not isinstance(doc, dict):
        raise UivnavError(f"site map {path} must be a YAML mapping")
    for key in ("name", "class_map", "resolution_m"):
        if key not in doc:
            raise UivnavError(f"site map {path} lacks the key {key!r}")
    scalars = {
        key: number(doc.get(key, default), f"site map {path}: {key}")
        for key, default in (("resolution_m", None), *DEFAULTS.items())
    }
    start = doc.get("start") or {}
    if not isinstance(start, dict):
        raise UivnavError(f"site map {path}: start must be a mapping, got {start!r}")
    pose = tuple(
        number(start.get(k, START_DEFAULTS[k]), f"site map {path}: start {k}") for k in START_KEYS
    )
    for key in ("class_map", "height_map"):
        if doc.get(key) is not None and not isinstance(doc[key], str):
            raise UivnavError(f"site map {path}: {key} must be a file name, got {doc[key]!r}")
    relief = _read_relief(path.parent / doc["height_map"]) if doc.get("height_map") else None
    return SiteRecord(
        name=str(doc["name"]),
        classes=_read_classes(path.parent / doc["class_map"]),
        ooi=str(doc.get("ooi", "oyster")),
        start=pose,
        relief=relief,
        **scalars,
    )


def write_site_map(site: SiteRecord, path: str | Path) -> Path:
    """Write ``NAME.yaml`` + ``NAME.png`` (+ ``NAME_height.png``); returns the YAML path.

    ``path`` is the YAML file, or a folder to hold ``<site.name>.yaml``."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml"):
        path = path / f"{site.name}.yaml"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UivnavError(f"cannot create {str(path.parent)!r} ({exc.strerror})") from None
    stem = path.stem
    save_png(classes_to_rgb(site.classes), path.parent / f"{stem}.png")
    height_name = None
    if site.relief is not None and np.any(site.relief != 0):
        height_name = f"{stem}_height.png"
        mm = np.clip(np.round(np.asarray(site.relief) * MM), 0, 65535).astype(np.uint16)
        save_png(mm, path.parent / height_name)
    doc = {
        "name": site.name,
        "class_map": f"{stem}.png",
        "resolution_m": float(site.resolution_m),
        "ooi": site.ooi,
        "obstacle_height_m": float(site.obstacle_height_m),
        "water_depth_m": float(site.water_depth_m),
        "start": {k: float(v) for k, v in zip(START_KEYS, site.start, strict=True)},
        "height_map": height_name,
    }
    return write_text(path, yaml.safe_dump(doc, sort_keys=False))
