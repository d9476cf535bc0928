"""The forward camera: pinhole intrinsics and its mounting on the vehicle (DESIGN.md)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from uivnav.errors import UivnavError


@dataclass(frozen=True)
class CameraConfig:
    """BlueROV2 low-light USB camera by default: 160×120 px, 80°×64° FOV, tilted 30° down."""

    width: int = 160  # image width, px
    height: int = 120  # image height, px
    hfov_deg: float = 80.0  # horizontal field of view, deg
    vfov_deg: float = 64.0  # vertical field of view, deg
    tilt_down_deg: float = 30.0  # tilt below horizontal, deg
    max_range_m: float = 20.0  # depth clip range, m

    def __post_init__(self) -> None:
        if not (8 <= self.width <= 4096 and 8 <= self.height <= 4096):
            raise UivnavError(f"camera size must be 8..4096 px, got {self.width}×{self.height}")
        for name in ("hfov_deg", "vfov_deg"):
            v = getattr(self, name)
            if not 1.0 <= v <= 170.0:
                raise UivnavError(f"camera {name} must be in [1, 170] degrees, got {v}")
        if not -90.0 <= self.tilt_down_deg <= 90.0:
            raise UivnavError(
                f"camera tilt_down_deg must be in [-90, 90], got {self.tilt_down_deg}"
            )
        if self.max_range_m <= 0:
            raise UivnavError(f"camera max_range_m must be positive, got {self.max_range_m}")

    @property
    def fx(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        return (self.height / 2.0) / math.tan(math.radians(self.vfov_deg) / 2.0)

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0

    def pixel_rays(self) -> np.ndarray:
        """Camera-frame ray per pixel centre, (H, W, 3), z-component 1 (x right, y down, z fwd)."""
        u = (np.arange(self.width) + 0.5 - self.cx) / self.fx
        v = (np.arange(self.height) + 0.5 - self.cy) / self.fy
        uu, vv = np.meshgrid(u, v)
        return np.stack([uu, vv, np.ones_like(uu)], axis=-1).astype(np.float32)

    def to_dict(self) -> dict:
        return asdict(self)


def camera_to_world(heading: float, pitch: float, tilt_down_deg: float) -> np.ndarray:
    """Rotation (3×3) taking camera-frame vectors (x right, y down, z forward) to world ENU.

    The optical axis points along the heading, pitched up by ``pitch - tilt`` radians. The
    columns are right, down = forward × right (right-handed camera) and forward, written out
    in scalars: the renderer calls this every frame, and ``np.cross``/``np.stack`` cost ~25 µs
    (the products are the ones ``np.cross`` forms, so the values are the same).
    """
    elev = pitch - math.radians(tilt_down_deg)
    ch, sh = math.cos(heading), math.sin(heading)
    ce, se = math.cos(elev), math.sin(elev)
    fx, fy = ce * ch, ce * sh  # forward = (fx, fy, se), right = (sh, -ch, 0)
    return np.array([[sh, se * ch, fx], [-ch, se * sh, fy], [0.0, -fx * ch - fy * sh, se]])


# --- domain randomization of the camera response ---------------------------------------------


def draw_camera_response(rng: np.random.Generator) -> dict[str, float]:
    """One randomized camera (white balance, exposure, gamma, vignetting, blur, JPEG, noise),
    drawn from ``rng``; :func:`apply_camera_response` applies it. Keys become ``dr_*`` columns."""
    wb = np.exp(rng.uniform(-0.35, 0.35, 3))
    return {
        "wb_r": float(wb[0]),
        "wb_g": float(wb[1]),
        "wb_b": float(wb[2]),
        "exposure_stops": float(rng.uniform(-1.5, 1.2)),
        "gamma": float(np.exp(rng.uniform(-0.45, 0.45))),
        "vignetting": float(rng.uniform(0.0, 0.6)),
        "blur_px": float(rng.uniform(0.4, 1.6) if rng.random() < 0.4 else 0.0),
        "jpeg_quality": float(rng.integers(15, 90) if rng.random() < 0.5 else 0),
        "noise": float(rng.uniform(0.0, 0.04)),
        "noise_seed": int(rng.integers(1 << 31)),  # exact in frames.csv
    }


def apply_camera_response(rgb: np.ndarray, params: dict[str, float]) -> np.ndarray:
    """``rgb`` (uint8 H×W×3, the renderer's gamma-2 encoding) seen through the camera of
    ``params`` (:func:`draw_camera_response`); the noise comes from ``params["noise_seed"]``."""
    import cv2

    lin = (rgb.astype(np.float32) / 255.0) ** 2
    gain = np.array([params["wb_r"], params["wb_g"], params["wb_b"]], np.float32)
    lin = lin * gain * np.float32(2.0 ** params["exposure_stops"])
    h, w = rgb.shape[:2]
    yy, xx = np.meshgrid(np.linspace(-1, 1, h), np.linspace(-1, 1, w), indexing="ij")
    lin = lin * (1.0 - params["vignetting"] * ((xx**2 + yy**2) / 2.0))[..., None].astype(np.float32)
    v = np.clip(lin, 0.0, 1.0) ** np.float32(0.5 / params["gamma"])
    if params["blur_px"] > 0:
        v = cv2.GaussianBlur(v, (0, 0), params["blur_px"])
    noise = np.random.default_rng(int(params["noise_seed"])).standard_normal(v.shape)
    v = v + np.float32(params["noise"]) * noise.astype(np.float32)
    out = np.clip(np.round(v * 255.0), 0, 255).astype(np.uint8)
    if params["jpeg_quality"] > 0:
        ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY,
                                                        int(params["jpeg_quality"])])  # fmt: skip
        if ok:
            out = np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
    return out
