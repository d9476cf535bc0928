"""Camera renderer: compiled heightfield ray marching of a survey site, with underwater optics.

Three modules: :mod:`uivnav.sim.render_scene` turns a site and a seed into the render grids,
:mod:`uivnav.sim.render_kernel` marches them (numba), and this one holds the jobs: the
:class:`Renderer` (look-up tables, threads, one call per frame), frame files and panels, and
``uivnav render``. :meth:`Renderer.render` returns a :class:`Frame`:

- ``depth``: z-depth (distance along the optical axis) of the hit, ``camera.max_range_m`` where
  nothing is hit within range. It is the depth of the rendered geometry: against a 30-step
  bisection the median error is ~10 µm and 99 % of pixels are within 7 mm (features thinner
  than the 5 cm sampling step can be missed).
- ``seg``: the site class (0 sand, 1 OOI, 2 obstacle) of the cell that was hit; 0 off the site
  (the seabed continues as sand outside the site rectangle) and where nothing is hit.
- ``rgb``: the underwater image-formation model of :mod:`uivnav.sim.optics`,
  ``I = J·exp(−β_D·r) + B∞·(1 − exp(−β_B·r))`` per channel, with ``r`` the range along the ray
  and ``J = albedo · shading · E·exp(−K_d·depth below the surface)``; rays without a hit see the
  veiling light (brighter towards the surface). The last quarter of the range fades into the
  veiling light so the range limit is not a hard edge. An auto-exposed camera with a partial
  white balance, gamma 2, then (only when an ``rng`` is passed) per-frame gain jitter and
  Gaussian pixel noise drawn from that ``rng``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import parallel_chunksize

from uivnav.errors import UivnavError, require_seed
from uivnav.files import save_png
from uivnav.sim.camera import CameraConfig, camera_to_world
from uivnav.sim.optics import DEFAULT_WATER, WaterType, water_type
from uivnav.sim.render_kernel import LUT_STEP_M, _render_kernel
from uivnav.sim.render_kernel import _encode as _encode  # re-exported: the noise test's entry
from uivnav.sim.render_kernel import _noise_sums as _noise_sums
from uivnav.sim.render_scene import LEVEL_CELLS, SUN, build_scene, randomize_scene, topdown_image
from uivnav.sim.vehicle import Pose
from uivnav.sim.world import SiteMap

ROW_CHUNK = 4  # image rows a render thread takes at a time (dynamic scheduling)


@dataclass(frozen=True)
class Frame:
    """One camera frame: RGB uint8 (H,W,3), z-depth float32 (H,W) metres, seg uint8 (H,W)."""

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray


class Renderer:
    """Renders :class:`Frame` s of a site seen by the vehicle's camera.

    ``seed`` fixes the procedural scene (shell and rock layout, textures); ``water`` is a
    preset name or a :class:`~uivnav.sim.optics.WaterType` and may be changed between frames.
    ``white_balance`` (0 none … 1 full) is how much the camera corrects the colour cast of the
    light at the seabed; ``noise_sigma`` (pixel noise, in 0..1 image units) and ``gain_jitter``
    (per-frame gain) apply when :meth:`render` gets an ``rng``; ``fine_step`` is the march step
    near the surface, in render cells.
    """

    def __init__(
        self,
        site: SiteMap,
        camera: CameraConfig | None = None,
        water: str | WaterType = DEFAULT_WATER,
        seed: int = 0,
        *,
        white_balance: float = 0.5,
        noise_sigma: float = 0.012,
        gain_jitter: float = 0.03,
        fine_step: float = 1.0,
    ) -> None:
        if not 0.0 <= white_balance <= 1.0:
            raise UivnavError(f"white_balance must be in [0, 1], got {white_balance}")
        if noise_sigma < 0 or gain_jitter < 0:
            raise UivnavError(
                f"noise_sigma and gain_jitter must be ≥ 0, got {noise_sigma}, {gain_jitter}"
            )
        if not 0.1 <= fine_step <= 2.0:
            raise UivnavError(f"fine_step must be in [0.1, 2] cells, got {fine_step}")
        self.site = site
        self.camera = camera or CameraConfig()
        self.seed = int(seed)
        self.white_balance = float(white_balance)
        self.noise_sigma = float(noise_sigma)
        self.gain_jitter = float(gain_jitter)
        self.fine_step = float(fine_step)
        self.scene = build_scene(site, self.seed)
        self._rays = np.ascontiguousarray(self.camera.pixel_rays(), np.float32)
        cells = self.scene.cells
        self._cell_bytes = cells.view(np.uint8).reshape(*cells.shape, -1)
        self._level_cells = np.array(LEVEL_CELLS, np.int64)
        self._sun = SUN.astype(np.float64)
        self._light_gain = 1.0  # randomize(): linear gain undoing the stored shading's scale
        h = self.camera.height
        self._row_stride = next(k for k in range(int(0.618 * h), 2 * h) if math.gcd(k, h) == 1)
        self.water = water

    @property
    def water(self) -> WaterType:
        return self._water

    @water.setter
    def water(self, value: str | WaterType) -> None:
        w = water_type(value)
        beta_d, beta_b, b_inf, k_d = w.as_array().astype(np.float64)
        # auto exposure at the seabed (z = 0, water_depth_m down) and a partial white balance;
        # the light at a hit at height z is then light · exp(K_d·z)
        ref = np.exp(-k_d * self.site.water_depth_m)
        light = (ref / ref.max()) ** (1.0 - self.white_balance)
        sc = self.scene
        z = (
            sc.min_height
            - 0.5
            + LUT_STEP_M * np.arange(int((sc.max_height - sc.min_height + 1.0) / LUT_STEP_M) + 2)
        )
        reach = self.camera.max_range_m * float(np.linalg.norm(self._rays, axis=-1).max()) + 1.0
        r = LUT_STEP_M * np.arange(int(reach / LUT_STEP_M) + 2)[:, None]
        self._water = w
        self._b_inf = b_inf
        self._lut_z = np.ascontiguousarray(light * np.exp(k_d * z[:, None]), np.float32)
        self._lut_z0 = float(z[0])
        self._lut_range = np.ascontiguousarray(
            np.concatenate([np.exp(-beta_d * r), b_inf * (1.0 - np.exp(-beta_b * r))], axis=1),
            np.float32,
        )

    def randomize(self, params: dict[str, float]) -> None:
        """Domain randomization: recolour and relight the scene with ``params`` (from
        :func:`uivnav.sim.render_scene.draw_scene_randomization`). Never called by default."""
        sun, gain = randomize_scene(self.scene, params)
        self._sun = np.ascontiguousarray(sun, np.float64)
        self._light_gain = float(gain)

    def render(self, pose: Pose, rng: np.random.Generator | None = None) -> Frame:
        """Render the camera view at ``pose``; ``rng`` adds sensor noise (None: noise-free)."""
        if not all(math.isfinite(v) for v in (pose.x, pose.y, pose.z, pose.heading, pose.pitch)):
            raise UivnavError(f"cannot render a pose that is not finite: {pose}")
        cam = self.camera
        rot = camera_to_world(pose.heading, pose.pitch, cam.tilt_down_deg)
        if rng is None:
            gain = np.ones(3)
            seed, sigma = np.uint64(0), 0.0
        else:
            z = rng.normal(size=4)  # the same draws as normal() then normal(size=3)
            gain = 1.0 + self.gain_jitter * (z[0] + 0.3 * z[1:])
            seed, sigma = np.uint64(rng.integers(0, 2**63)), self.noise_sigma
        if self._light_gain != 1.0:
            gain = gain * self._light_gain
        sc, site = self.scene, self.site
        params = np.array(
            [sc.fine_m, site.resolution_m, site.obstacle_height_m, sc.max_height, sc.outside_max,
             cam.max_range_m, self.fine_step, sigma, self._lut_z0, self._row_stride],
        )  # fmt: skip
        rgb = np.empty((cam.height, cam.width, 3), np.uint8)
        depth = np.empty((cam.height, cam.width), np.float32)
        seg = np.empty((cam.height, cam.width), np.uint8)
        with parallel_chunksize(ROW_CHUNK):  # threads take rows as they free up
            _render_kernel(
                self._rays, rot, np.array([pose.x, pose.y, pose.z]), sc.cells,
                self._cell_bytes, sc.classes, sc.relief, sc.tile_height, sc.tile_tex, sc.levels,
                self._level_cells, params, self._sun, self._b_inf, self._lut_range, self._lut_z,
                seed, gain, rgb, depth, seg,
            )  # fmt: skip
        return Frame(rgb, depth, seg)


def draw_vehicle_light(rng: np.random.Generator) -> dict[str, float]:
    """A lamp beside the camera (on in 30 % of draws): power and beam half-width."""
    on = rng.random() < 0.3
    return {
        "lamp_power": float(np.exp(rng.uniform(np.log(1.0), np.log(30.0))) if on else 0.0),
        "lamp_beam_deg": float(rng.uniform(20.0, 60.0)),
    }


def add_vehicle_light(
    rgb: np.ndarray, depth: np.ndarray, camera: CameraConfig, water: WaterType, params: dict
) -> np.ndarray:
    """``rgb`` (uint8, gamma 2) with the light of a lamp at the camera: the lit surface gets
    ``power · spot · exp(−2 β_D r) / r²`` more (relative to its light), the water a glow of
    backscatter along the beam."""
    power = params["lamp_power"]
    if power <= 0:
        return rgb
    rays = camera.pixel_rays()
    norm = np.linalg.norm(rays, axis=-1)
    theta = np.degrees(np.arccos(1.0 / norm))
    spot = np.exp(-((theta / params["lamp_beam_deg"]) ** 2))[..., None]
    r = (depth * norm)[..., None]
    beta_d, beta_b = np.array(water.beta_d), np.array(water.beta_b)
    hit = (depth < camera.max_range_m * 0.999)[..., None]
    lin = (rgb.astype(np.float32) / 255.0) ** 2
    boost = power * spot * np.exp(-2.0 * beta_d * r) / np.maximum(r, 0.3) ** 2
    b_inf = np.array(water.b_inf)
    glow = (
        0.03
        * power
        * spot
        * b_inf
        / (b_inf.max() + 1e-6)
        * (1 - np.exp(-beta_b * np.minimum(r, 4.0)))
    )
    lin = lin * (1.0 + np.where(hit, boost, 0.0)) + glow
    return np.clip(np.round(np.sqrt(np.clip(lin, 0, 1)) * 255.0), 0, 255).astype(np.uint8)


# --- image files and ``uivnav render`` -------------------------------------------------------


def save_frame(frame: Frame, out_dir: Path, stem: str) -> list[Path]:
    """Write ``rgb/STEM.png``, ``depth/STEM.png`` (16-bit mm) and ``seg/STEM.png`` (8-bit)."""
    paths = []
    depth_mm = np.clip(np.round(frame.depth * 1000.0), 0, 65535).astype(np.uint16)
    for sub, img in (("rgb", frame.rgb), ("depth", depth_mm), ("seg", frame.seg)):
        (out_dir / sub).mkdir(parents=True, exist_ok=True)
        path = out_dir / sub / f"{stem}.png"
        save_png(img, path)
        paths.append(path)
    return paths


SEG_COLOURS = np.array([[40, 40, 40], [0, 200, 0], [220, 30, 30]], np.uint8)


def frame_panel(frame: Frame, max_range_m: float) -> np.ndarray:
    """Side-by-side RGB | depth (near bright, far dark) | seg (grey sand, green OOI, red
    obstacle), for looking at frames."""
    d = 1.0 - np.clip(frame.depth / max_range_m, 0.0, 1.0)
    depth_img = np.repeat((d * 255).astype(np.uint8)[..., None], 3, axis=-1)
    return np.concatenate([frame.rgb, depth_img, SEG_COLOURS[frame.seg]], axis=1)


@dataclass(frozen=True)
class RenderJob:
    """``uivnav render``: frames along a short straight path from the site's start."""

    site: SiteMap
    out: Path
    frames: int = 4
    water: str = DEFAULT_WATER
    seed: int = 0
    camera: CameraConfig = CameraConfig()
    step_m: float = 1.0
    noise: bool = True

    def __post_init__(self) -> None:
        if not 1 <= self.frames <= 10000:
            raise UivnavError(f"frames must be 1..10000, got {self.frames}")
        if not 0.0 <= self.step_m <= 10.0:
            raise UivnavError(f"step_m must be in [0, 10], got {self.step_m}")
        require_seed(self.seed)
        water_type(self.water)


def render_job(job: RenderJob) -> list[Path]:
    """Render ``job.frames`` frames, one every ``step_m`` along the start heading (stopping
    before an obstacle or the site edge), write them with panels and ``topdown.png``."""
    from tqdm import tqdm

    from uivnav.actions import HOLD
    from uivnav.sim.vehicle import VehicleConfig, start_pose, step

    renderer = Renderer(job.site, job.camera, job.water, job.seed)
    rng = np.random.default_rng(job.seed) if job.noise else None
    job.out.mkdir(parents=True, exist_ok=True)
    pose = start_pose(job.site)
    vcfg = VehicleConfig(speed_mps=max(job.step_m, 1e-3), period_s=1.0) if job.step_m else None
    written, track = [], []
    for n in tqdm(range(job.frames), desc="render", unit="frame", disable=job.frames < 20):
        frame = renderer.render(pose, rng)
        written += save_frame(frame, job.out, f"{n:06d}")
        (job.out / "panel").mkdir(exist_ok=True)
        panel_path = job.out / "panel" / f"{n:06d}.png"
        save_png(frame_panel(frame, job.camera.max_range_m), panel_path)
        written.append(panel_path)
        track.append((pose.x, pose.y))
        if vcfg is not None:
            result = step(job.site, pose, HOLD, vcfg)
            if not (result.collided or result.out_of_site):
                pose = result.pose
    scale = max(1, min(4, round(800 / max(job.site.rows, job.site.cols))))
    top = topdown_image(job.site, scale)
    for x, y in track:
        col = int(x / job.site.resolution_m * scale)
        row = int((job.site.height_m - y) / job.site.resolution_m * scale)
        top[max(row - 2, 0) : row + 3, max(col - 2, 0) : col + 3] = (255, 220, 0)
    save_png(top, job.out / "topdown.png")
    written.append(job.out / "topdown.png")
    return written
