"""Atomic file writes shared by every stage: write a temporary file beside, then rename."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image


def save_png(img: np.ndarray, path: str | Path) -> Path:
    """Write ``img`` (uint8 H×W×3 / H×W, or uint16 H×W) as a PNG atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    Image.fromarray(img).save(tmp, format="PNG")
    os.replace(tmp, path)
    return path


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path
