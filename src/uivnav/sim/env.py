"""Gymnasium environment ``uivnav/Survey-v0``: fly a survey site with the paper's action classes.

- Observation (``Dict``): ``rgb`` uint8 (H, W, 3), ``depth`` float32 (H, W) metres in
  ``[0, camera.max_range_m]``, ``seg`` uint8 (H, W) in {0, 1, 2}, ``attitude`` float32
  ``[pitch (rad), altitude above what is beneath (m)]``.
- Action: ``MultiDiscrete([7, 7])`` = (yaw class, pitch class), decoded by
  :meth:`uivnav.actions.Action.from_array` and applied by :func:`uivnav.sim.vehicle.step`.
- Reward: metres of ground track over OOI in the step, minus ``crash_penalty`` when the step
  ends in a collision or the vehicle is lost (imitation learning ignores it; it is for RL users).
- ``terminated``: collision, or lost (more than ``LOST_OUTSIDE_M`` beyond the site map: the world
  goes on as sand there, docs/design.md). ``truncated``: the distance budget is used up.
- ``info``: ``pose`` (x, y, z, heading, pitch), ``collided``, ``lost``, ``out_of_site`` (the step
  swept beyond the map), ``distance_m`` and ``metrics`` (the
  :class:`~uivnav.sim.metrics.MetricsAccumulator` summary so far).

All randomness (random start, random water, sensor noise) comes from ``self.np_random``, so
the same seed gives the same frames and trajectory.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from scipy import ndimage

from uivnav.actions import N_CLASSES, Action
from uivnav.errors import UivnavError, require_budget
from uivnav.sim.camera import CameraConfig
from uivnav.sim.metrics import MetricsAccumulator
from uivnav.sim.optics import WaterType, random_water, water_type
from uivnav.sim.render import Renderer
from uivnav.sim.rollout import LOST_OUTSIDE_M
from uivnav.sim.vehicle import Pose, VehicleConfig, altitude, start_pose
from uivnav.sim.vehicle import step as vehicle_step
from uivnav.sim.world import OBSTACLE, SiteMap

START_CLEARANCE_M = 2.0  # random starts keep this far from obstacles and the site edge


class SurveyEnv(gym.Env):
    """Survey a site (a named scenario or a :class:`SiteMap`) with the forward camera.

    ``water="random"`` draws a new water type each episode; ``render_seed`` fixes the procedural
    scene detail (shells, rocks, textures).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        scenario: str | None = None,
        site: SiteMap | None = None,
        camera: CameraConfig | None = None,
        water: str | WaterType = "coastal_1C",
        vehicle: VehicleConfig | None = None,
        budget_m: float = 200.0,
        random_start: bool = False,
        render_seed: int = 0,
        crash_penalty: float = 10.0,
        usable_range_m: float = 10.0,
        render_mode: str | None = None,
    ) -> None:
        if scenario is not None and site is not None:
            raise UivnavError("give either a scenario name or a site, not both")
        if site is None:
            from uivnav.sim.scenarios import scenario as load_scenario

            site = load_scenario(scenario or "grid_world")
        require_budget(budget_m)
        if render_mode not in (None, "rgb_array"):
            raise UivnavError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.site = site
        self.camera = camera or CameraConfig()
        self.vehicle = vehicle or VehicleConfig()
        self.budget_m = float(budget_m)
        self.random_start = bool(random_start)
        self.crash_penalty = float(crash_penalty)
        self.usable_range_m = float(usable_range_m)
        self.render_mode = render_mode
        self._random_water = isinstance(water, str) and water == "random"
        self.renderer = Renderer(
            site,
            self.camera,
            "coastal_1C" if self._random_water else water_type(water),
            render_seed,
        )
        h, w = self.camera.height, self.camera.width
        max_pitch = math.radians(self.vehicle.max_pitch_deg)
        self.observation_space = spaces.Dict(
            {
                "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
                "depth": spaces.Box(0.0, self.camera.max_range_m, (h, w), np.float32),
                "seg": spaces.Box(0, 2, (h, w), np.uint8),
                "attitude": spaces.Box(
                    np.array([-max_pitch, 0.0], np.float32),
                    np.array([max_pitch, site.water_depth_m], np.float32),
                    dtype=np.float32,
                ),
            }
        )
        self.action_space = spaces.MultiDiscrete([N_CLASSES, N_CLASSES])
        self._starts = self._start_cells() if self.random_start else None
        self.pose: Pose | None = None
        self._frame = None

    def _start_cells(self) -> np.ndarray:
        """(row, col) of cells a random start may use: clear of obstacles and the edge."""
        site = self.site
        clear = ndimage.distance_transform_edt(site.classes != OBSTACLE) * site.resolution_m
        xs, ys = site.cell_centres()
        margin = min(START_CLEARANCE_M, 0.25 * min(site.width_m, site.height_m))
        ok = (clear > START_CLEARANCE_M) & (
            (xs[None, :] > margin)
            & (xs[None, :] < site.width_m - margin)
            & (ys[:, None] > margin)
            & (ys[:, None] < site.height_m - margin)
        )
        cells = np.argwhere(ok)
        if cells.size == 0:
            raise UivnavError(f"site {site.name!r} has no cell clear enough for a random start")
        return cells

    def _draw_start(self) -> Pose:
        rng = self.np_random
        row, col = self._starts[int(rng.integers(len(self._starts)))]
        xs, ys = self.site.cell_centres()
        x, y = float(xs[col]), float(ys[row])
        ground = float(self.site.surface_height(x, y))
        top = self.site.water_depth_m - self.vehicle.surface_margin_m
        z = min(ground + self.site.start.altitude_m, top)
        return Pose(x, y, z, float(rng.uniform(0.0, 2 * math.pi)), 0.0)

    def _observe(self) -> dict:
        frame = self.renderer.render(self.pose, self.np_random)
        self._frame = frame
        alt = float(np.clip(altitude(self.site, self.pose), 0.0, self.site.water_depth_m))
        return {
            "rgb": frame.rgb,
            "depth": frame.depth,
            "seg": frame.seg,
            "attitude": np.array([self.pose.pitch, alt], np.float32),
        }

    def _info(self, collided: bool = False, out_of_site: bool = False, lost: bool = False) -> dict:
        return {
            "pose": self.pose.as_array(),
            "collided": bool(collided),
            "lost": bool(lost),
            "out_of_site": bool(out_of_site),
            "distance_m": float(self._distance),
            "metrics": self._metrics.summary(),
            "water": self.renderer.water.name,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._random_water:
            self.renderer.water = random_water(self.np_random)
        self.pose = self._draw_start() if self.random_start else start_pose(self.site)
        self._distance = 0.0
        self._metrics = MetricsAccumulator(
            self.site, self.camera, self.usable_range_m, self.budget_m
        )
        self._metrics.look(self.pose)
        return self._observe(), self._info()

    def step(self, action):
        if self.pose is None:
            raise UivnavError("call reset() before step()")
        act = Action.from_array(np.asarray(action).reshape(-1))
        before = self._metrics.ooi_distance_m
        result = vehicle_step(self.site, self.pose, act, self.vehicle)
        self._metrics.add(result)
        self.pose = result.pose
        self._distance += result.distance_m
        lost = bool(self.site.distance_outside(self.pose.x, self.pose.y) > LOST_OUTSIDE_M)
        terminated = result.collided or lost
        truncated = not terminated and self._distance >= self.budget_m - 1e-9
        reward = self._metrics.ooi_distance_m - before
        if terminated:
            reward -= self.crash_penalty
        obs = self._observe()
        info = self._info(result.collided, result.out_of_site, lost)
        return obs, float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array" and self._frame is not None:
            return self._frame.rgb.copy()
        return None
