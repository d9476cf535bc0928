"""Own footage as a dataset folder: frames of a video or a folder of images (no ground truth).

The paper's real workflow: frames of a dive become a dataset folder (``frames.csv`` + ``rgb/``),
``uivnav ir`` fills ``ir/`` from the nets, the labelling GUI labels them and ``train-policy``
trains on them. With ``masks`` (hand-drawn OOI masks, one PNG per image with the same stem),
the folder also gets ``seg/``, so ``train-seg --init`` can fine-tune the segmentation net on
it and ``perception-eval`` can score masks without depth (docs/own-footage.md).

Frames of another size than the camera's are centre-cropped to the camera's aspect ratio (the
largest centred window) and resized (area averaging when shrinking), masks the same way with
nearest-neighbour; ``resize="refuse"`` makes any other size an error instead. RGBA images
lose their alpha channel, greyscale and palette images are expanded to RGB. Mask values are
class ids (0 background, 1 OOI, 2 obstacle) or a binary 0/255 mask (255 = OOI); anything else
is an error naming the file. Frames are grouped into ``world`` names of ``group`` consecutive
frames, so a split by site keeps neighbouring frames together. Everything is written into a
temporary sibling folder and renamed when complete: an error leaves nothing at ``out``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from uivnav.errors import UivnavError
from uivnav.files import atomic_folder, save_png
from uivnav.io.frames import append_frames
from uivnav.io.images import decode_png
from uivnav.io.layout import frame_path, make_folders

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
RESIZE_MODES = ("crop", "refuse")
RGB_MODES = ("RGB", "RGBA", "L", "LA", "P", "CMYK", "YCbCr")


@dataclass(frozen=True)
class FootageConfig:
    """``uivnav dataset --from-video FILE`` / ``--from-images DIR`` into ``out``."""

    source: str
    out: str  # dataset folder
    kind: str = "video"  # video | images
    masks: str | None = None  # images only: a folder of mask PNGs named like the images
    every: int = 1  # video: keep every n-th frame
    max_frames: int | None = None  # import at most this many frames
    width: int = 160  # image width, px (other sizes: see --resize)
    height: int = 120  # image height, px
    resize: str = "crop"  # crop | refuse
    group: int = 5  # consecutive frames per world name
    ooi: str = "oyster"  # OOI kind of the footage: oyster | rock

    def __post_init__(self) -> None:
        from uivnav.sim.world import OOI_KINDS

        if self.kind not in ("video", "images"):
            raise UivnavError(f"footage kind must be 'video' or 'images', got {self.kind!r}")
        if self.masks is not None and self.kind != "images":
            raise UivnavError("masks go with --from-images (annotated frames as image files)")
        if self.every < 1 or self.group < 1:
            raise UivnavError(f"every and group must be ≥ 1, got {self.every} and {self.group}")
        if self.max_frames is not None and self.max_frames < 1:
            raise UivnavError(f"max_frames must be ≥ 1, got {self.max_frames}")
        if not (8 <= self.width <= 4096 and 8 <= self.height <= 4096):
            raise UivnavError(f"image size must be 8..4096 px, got {self.width}×{self.height}")
        if self.resize not in RESIZE_MODES:
            raise UivnavError(f"resize must be one of {RESIZE_MODES}, got {self.resize!r}")
        if self.ooi not in OOI_KINDS:
            raise UivnavError(f"ooi must be one of {OOI_KINDS}, got {self.ooi!r}")


def crop_box(w: int, h: int, width: int, height: int) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)``: the largest centred window of a w×h frame with width:height."""
    if w * height > h * width:  # too wide: crop the sides
        cw = max(1, round(h * width / height))
        x0 = (w - cw) // 2
        return x0, 0, x0 + cw, h
    ch = max(1, round(w * height / width))
    y0 = (h - ch) // 2
    return 0, y0, w, y0 + ch


def fit_frame(img: np.ndarray, cfg: FootageConfig, name: str, nearest: bool = False) -> np.ndarray:
    """``img`` at the camera size: unchanged, centre-cropped and resized, or refused."""
    h, w = img.shape[:2]
    if (w, h) == (cfg.width, cfg.height):
        return img
    if cfg.resize == "refuse":
        raise UivnavError(
            f"{name} is {w}×{h} px, not the camera's {cfg.width}×{cfg.height} (use --resize crop "
            "for a centre crop and resize)"
        )
    x0, y0, x1, y1 = crop_box(w, h, cfg.width, cfg.height)
    crop = img[y0:y1, x0:x1]
    shrink = crop.shape[1] > cfg.width
    interp = cv2.INTER_NEAREST if nearest else (cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return cv2.resize(crop, (cfg.width, cfg.height), interpolation=interp)


def _video_frames(cfg: FootageConfig) -> Iterator[tuple[str, np.ndarray]]:
    path = Path(cfg.source)
    if not path.is_file():
        raise UivnavError(f"video {path} does not exist")
    cap = cv2.VideoCapture(str(path))
    try:
        ok, frame = cap.read() if cap.isOpened() else (False, None)
        if not ok or frame is None:
            raise UivnavError(f"cannot decode video {path} (no frame could be read)")
        k = 0
        while ok:
            if k % cfg.every == 0:
                yield f"{path.name} frame {k}", cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
            ok, frame = cap.read()
            k += 1
    finally:
        cap.release()


def _image_rgb(path: Path) -> np.ndarray:
    img = decode_png(path, "image")
    if img.mode not in RGB_MODES:
        raise UivnavError(f"image {path} has mode {img.mode!r}; give 8-bit RGB, RGBA or grey")
    return np.array(img.convert("RGB"))


def read_mask(path: Path, size: tuple[int, int]) -> np.ndarray:
    """A hand-drawn mask as class ids (uint8 HxW); ``size`` (W, H) is its image's size."""
    img = decode_png(path, "mask")
    if img.size != size:
        raise UivnavError(
            f"mask {path} is {img.size[0]}×{img.size[1]} px, its image {size[0]}×{size[1]}"
        )
    if img.mode not in ("L", "P", "1", "RGB"):
        raise UivnavError(f"mask {path} has mode {img.mode!r}; give an 8-bit greyscale PNG")
    arr = np.array(img.convert("L") if img.mode == "1" else img)
    if arr.ndim == 3:
        if not (arr == arr[..., :1]).all():
            raise UivnavError(f"mask {path} is coloured; give one class id per pixel (grey)")
        arr = arr[..., 0]
    values = set(np.unique(arr).tolist())
    if values <= {0, 255}:
        return (arr == 255).astype(np.uint8)
    if values <= {0, 1, 2}:
        return arr.astype(np.uint8)
    bad = sorted(values - {0, 1, 2, 255})[:3] or sorted(values)
    raise UivnavError(
        f"mask {path} holds values {bad}; give class ids 0 (background), 1 (OOI), 2 (obstacle) "
        "or a 0/255 mask"
    )


def _image_frames(cfg: FootageConfig) -> Iterator[tuple[str, np.ndarray, np.ndarray | None]]:
    folder = Path(cfg.source)
    if not folder.is_dir():
        raise UivnavError(f"image folder {folder} does not exist")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise UivnavError(f"{folder} holds no images ({', '.join(IMAGE_SUFFIXES)})")
    masks = Path(cfg.masks) if cfg.masks else None
    if masks is not None and not masks.is_dir():
        raise UivnavError(f"mask folder {masks} does not exist")
    for path in files:
        rgb = _image_rgb(path)
        mask = None
        if masks is not None:
            mask_path = masks / f"{path.stem}.png"
            if not mask_path.is_file():
                raise UivnavError(f"image {path} has no mask {mask_path}")
            mask = read_mask(mask_path, (rgb.shape[1], rgb.shape[0]))
        yield str(path), rgb, mask


def import_footage(cfg: FootageConfig) -> tuple[Path, int]:
    """Write the dataset folder ``cfg.out``; returns it and its number of frames."""
    out = Path(cfg.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UivnavError(f"{out} exists and is not empty; give a new --out")
    name = Path(cfg.source).stem or "footage"
    if cfg.kind == "video":
        frames = ((n, rgb, None) for n, rgb in _video_frames(cfg))
    else:
        frames = _image_frames(cfg)
    with atomic_folder(out) as tmp:
        make_folders(tmp, ("rgb", "seg") if cfg.masks else ("rgb",))
        rows = []
        for fid, (source, rgb, mask) in enumerate(frames):
            if cfg.max_frames is not None and fid >= cfg.max_frames:
                break
            save_png(np.ascontiguousarray(fit_frame(rgb, cfg, source)), frame_path(tmp, "rgb", fid))
            if mask is not None:
                seg = fit_frame(mask, cfg, f"mask of {source}", nearest=True)
                save_png(np.ascontiguousarray(seg), frame_path(tmp, "seg", fid))
            rows.append(
                {
                    "frame_id": fid,
                    "world": f"{name}_{fid // cfg.group:04d}",
                    "site_index": -1,  # not a `uivnav dataset` site
                    "ooi": cfg.ooi,
                    "site_seed": -1,  # real frames: no seeds
                    "seed": -1,
                    "width": cfg.width,
                    "height": cfg.height,
                }
            )
        append_frames(tmp, rows)
    return out, len(rows)
