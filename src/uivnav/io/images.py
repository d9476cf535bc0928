"""The image codecs of a dataset folder (docs/design.md): RGB, depth, seg and IR PNGs.

On disk: RGB and IR are 8-bit RGB PNGs, depth a 16-bit greyscale PNG in millimetres, seg an
8-bit greyscale PNG of class ids (0 sand, 1 OOI, 2 obstacle). Every reader decodes the whole
file and checks mode (and size, when given), so a missing, truncated, wrong-mode or wrong-sized
image is a one-line UivnavError naming the file, never a traceback deep in training.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from PIL import Image

from uivnav.errors import UivnavError
from uivnav.files import save_png

MM = 1000.0  # depth PNG units per metre
SEG_MAX_ID = 2
DEPTH_MODES = ("I;16", "I;16B", "I;16L", "I")

__all__ = [
    "MM",
    "SEG_MAX_ID",
    "decode_png",
    "depth_to_mm",
    "read_depth",
    "read_ir",
    "read_rgb",
    "read_seg",
    "save_png",
    "write_depth",
]


def decode_png(path: str | Path, what: str = "image") -> Image.Image:
    """Open and fully decode an image; a missing or unreadable file is a UivnavError."""
    path = Path(path)
    if not path.is_file():
        raise UivnavError(f"{what} {path} does not exist")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(path)
            img.load()
    except (OSError, ValueError, SyntaxError, EOFError, Image.DecompressionBombError,
            Image.DecompressionBombWarning) as exc:  # fmt: skip
        reason = " ".join(str(exc).replace(str(path), "").split()) or type(exc).__name__
        raise UivnavError(f"{what} {path} is corrupt or not a readable PNG ({reason})") from None
    return img


def _check_size(img: Image.Image, path: Path, what: str, size: tuple[int, int] | None) -> None:
    if size is not None and img.size != tuple(size):
        raise UivnavError(
            f"{what} {path} is {img.size[0]}×{img.size[1]} px, expected {size[0]}×{size[1]}"
        )


def _rgb(path: Path, what: str, size: tuple[int, int] | None) -> np.ndarray:
    img = decode_png(path, what)
    _check_size(img, path, what, size)
    if img.mode not in ("RGB", "RGBA"):
        raise UivnavError(f"{what} {path} has mode {img.mode!r}, expected 8-bit 'RGB'")
    arr = np.array(img)  # a writable copy
    return arr if arr.shape[2] == 3 else np.ascontiguousarray(arr[..., :3])


def read_rgb(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """An RGB PNG as ``uint8 (H, W, 3)`` (an alpha channel is dropped); ``size`` is (W, H)."""
    return _rgb(Path(path), "RGB image", size)


def read_ir(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """An IR PNG (SegDepth, Algorithm 1) as ``uint8 (H, W, 3)``."""
    return _rgb(Path(path), "IR image", size)


def read_depth(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """A 16-bit millimetre depth PNG as ``float32 (H, W)`` metres."""
    path = Path(path)
    img = decode_png(path, "depth image")
    _check_size(img, path, "depth image", size)
    if img.mode not in DEPTH_MODES:
        raise UivnavError(
            f"depth image {path} is mode {img.mode!r}; expected a 16-bit greyscale PNG (mm)"
        )
    arr = np.asarray(img)
    if arr.min(initial=0) < 0:
        raise UivnavError(f"depth image {path} holds negative values")
    return arr.astype(np.float32) / MM


def read_seg(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """An 8-bit class-id PNG as ``uint8 (H, W)`` (ids 0 sand, 1 OOI, 2 obstacle)."""
    path = Path(path)
    img = decode_png(path, "seg image")
    _check_size(img, path, "seg image", size)
    if img.mode != "L":
        raise UivnavError(f"seg image {path} has mode {img.mode!r}, expected 8-bit greyscale 'L'")
    arr = np.array(img)
    if arr.max(initial=0) > SEG_MAX_ID:
        raise UivnavError(f"seg image {path} holds class id {arr.max()} > {SEG_MAX_ID}")
    return arr


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Depth in metres → the ``uint16`` millimetres of a depth PNG (clipped to 0..65.535 m)."""
    mm = np.nan_to_num(np.asarray(depth_m, np.float64) * MM, nan=0.0, posinf=65535, neginf=0)
    return np.clip(np.round(mm), 0, 65535).astype(np.uint16)


def write_depth(depth_m: np.ndarray, path: str | Path) -> Path:
    """Write a depth map (metres) as a 16-bit millimetre PNG, atomically."""
    return save_png(depth_to_mm(depth_m), path)
