"""The programmed expert: the diver's three labelling objectives applied to one camera frame.

The expert sees what a diver labelling the IR sees — one frame's depth and segmentation (ground
truth from the simulator) — plus the vehicle's pitch from its attitude sensor when known. It
never uses the site map, the vehicle position or earlier frames, so a policy can learn it.

**Geometry.** Every pixel with a return becomes a 3-D point (ray × z-depth). The seabed plane
beneath the camera is found from the ground pixels (sand and OOI): with a known pitch the "up"
direction is known and the altitude is the median height of the camera above them; without one
a plane is fitted to them (least squares, one trimming pass), giving both. Points are then
expressed in a level frame: forward and left distance along the seabed and height above it.

**Candidates.** Yaw class ``c`` is scored by the path the vehicle would fly if it kept that
command: turn by the class's angle each step for ``turn_steps`` steps, then straight on, up to
``look_ahead_m``, one ``step_m`` per control period.

1. *Move towards OOI* — each OOI pixel adds the seabed area it covers
   (``depth² / (fx·fy·|up·ray|)``, so a far patch counts by its true size, not its apparent one),
   weighted by ``exp(−d²/2σ²)`` with ``d`` its distance from the path (σ = ``swath_m``).
2. *Larger areas further away* — the area weighting already makes a large far patch outweigh a
   small near one; the discount ``exp(−s / range_scale_m)`` of the along-path distance ``s`` is
   deliberately mild, so OOI within a few metres only wins when the far areas are not larger.
3. *Avoid obstacles* — safety is judged on the path that keeps the class's turn (the manoeuvre
   the vehicle can hold): an obstacle pixel higher than ``altitude − clearance_m`` above the
   seabed blocks it from the first along-path distance at which it comes within ``corridor_m``.
   Paths blocked closer than ``danger_m`` are out; among the rest the best OOI score wins, a
   smaller turn winning any near-tie (within ``straight_margin``), so straight wins ties. When
   every path is blocked the one blocked furthest away wins (within 0.5 m: the harder turn, to
   the side with fewer obstacle pixels) and the vehicle climbs.

With no OOI in view (score below ``min_ooi_m2``) the expert searches as a diver would: it
sweeps in one direction (``search = "left"``, the default, or ``"right"``: the hardest free
turn, a circle of about 24 control steps) until OOI comes into view, still avoiding obstacles;
``"straight"`` flies on instead. Sweeping keeps the vehicle near the reef it just left: on 12
generated validation sites (never the benchmark scenarios) the straight expert left the site in
every run, after 26 m on average; the sweeping one in 8 of 12, after 67 m, with a higher OOI
fraction (0.53 vs 0.43). One fixed direction keeps the labels of similar empty frames
consistent; it also means the labels are not mirror-symmetric, so policies trained on them use
no flip augmentation (``uivnav.policy.train.TrainConfig.flip``).

**Confined water** (``confined``, on by default; docs/safety.md). The paths above are judged
at cruise, and a vehicle that cannot stop meets a wall it cannot turn away from in time. The
vehicle can slow, stop and yaw in place (``Action.surge``), so the expert, which reads the
ground-truth depth, also measures the *clearance* along the bearing each yaw class turns to
(the motion of a period follows the turn): the distance to the nearest obstacle point in the
vehicle's height band inside a corridor ``±wall_corridor_m`` wide. A surge ``s`` is allowed
along a bearing when the period's run from the current speed ``u₀`` towards ``s`` plus the
braking distance after it plus ``wall_margin_m`` fit in the clearance (the safety layer's rule,
from the vehicle's surge profile). The chosen class flies at the fastest allowed surge (cruise,
slow); when not even slow fits it **stops and turns in place**: surge 0, the hardest yaw class
towards the freer side (the mean free range of thin rays on the bearings the camera sees on
each side, 5°–40°; a tie goes the search direction), and it keeps turning that way until the
clearance straight ahead is ``resume_m``, then hands back to the objectives above.
The yaw class it labels is the turn it takes. ``confined=False`` is the cruise-only expert.

**Pitch** holds the survey altitude: the target pitch is ``atan((target − altitude) /
(climb_steps · step_m))`` clipped to ±``max_pitch_deg``, +``max_pitch_deg`` when every path is
blocked, level when the altitude is unknown; the pitch class is the change from the current
pitch to it, to the nearest class, at most ``max_pitch_step`` classes (5°) a period unless every
path is blocked — the nose eased towards the target as the expert flies it itself, so frames
far from the survey altitude (most of a behaviour-cloning set, and DAgger's states) are not
labelled with the ±15° classes it never flies (docs/policy.md, "Pitch"). Turning in place it
holds the altitude (no climb).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from uivnav.actions import CENTER_CLASS, N_CLASSES, Action, ActionTable
from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.vehicle import stopping_run_m
from uivnav.sim.world import OBSTACLE, OOI

SEARCH_MODES = ("straight", "left", "right")
MIN_GROUND_POINTS = 30
SAMPLE_M = 0.25  # spacing of the points along a candidate path checked against obstacles
BLOCK_TIE_M = 0.5  # blocking distances this close count as a tie
SURGES = (1.0, 0.5)  # cruise, slow: what the teacher flies before it stops
SIDE_BEARINGS_DEG = np.arange(5.0, 40.1, 5.0)  # bearings either side that choose a turn's side
SIDE_TIE_M = 0.25  # mean free ranges this close: no side is freer
SIDE_RAY_M = 0.1  # half-width of the rays that measure a side's free range


@dataclass(frozen=True)
class ExpertConfig:
    """How the expert scores candidates (see the module docstring)."""

    target_altitude_m: float = 5.0  # survey altitude, m
    step_m: float = 1.0  # path length per control period, m
    look_ahead_m: float = 14.0  # how far each candidate path is judged, m
    turn_steps: int = 3  # periods a candidate path keeps its turn
    swath_m: float = 1.0  # σ of an OOI pixel's weight by its distance from the path, m
    range_scale_m: float = 25.0  # distance discount of OOI along the path, m
    danger_m: float = 7.0  # paths blocked closer than this are out, m
    corridor_m: float = 1.5  # half-width of the corridor an obstacle blocks, m
    clearance_m: float = 1.5  # obstacles higher than altitude − this block a path, m
    min_ooi_m2: float = 0.5  # less OOI area in view than this: search, m²
    straight_margin: float = 0.1  # near-tie margin within which the smaller turn wins
    search: str = "left"  # with no OOI in view: left | right (sweep) | straight
    max_pitch_deg: float = 20.0  # largest target pitch, deg
    climb_steps: float = 3.0  # periods to regain the survey altitude
    # largest pitch change a period while the way is free, in classes (a diver eases the nose
    # towards the target pitch; every path blocked: it climbs at once)
    max_pitch_step: int = 1
    pixel_stride: int = 2  # use every n-th pixel of the frame
    confined: bool = True  # slow, stop and turn in place before walls (False: cruise only)
    period_s: float = 2.0  # control period (s): step_m / period_s is the cruise speed
    surge_accel_mps2: float = 0.25  # the vehicle's surge acceleration (braking distance)
    wall_corridor_m: float = 0.5  # half-width of the corridor whose clearance sets the surge
    wall_margin_m: float = 0.5  # kept between the stopped vehicle and the nearest obstacle
    resume_m: float = 3.0  # clearance straight ahead that ends a turn in place

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if isinstance(value, float) and not math.isfinite(value):
                raise UivnavError(f"expert {name} must be a finite number, got {value!r}")
        if not isinstance(self.confined, bool):
            raise UivnavError(f"expert confined must be true or false, got {self.confined!r}")
        positive = (
            "target_altitude_m",
            "step_m",
            "look_ahead_m",
            "swath_m",
            "range_scale_m",
            "danger_m",
            "corridor_m",
            "climb_steps",
            "period_s",
            "surge_accel_mps2",
            "wall_corridor_m",
            "resume_m",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise UivnavError(f"expert {name} must be positive, got {getattr(self, name)!r}")
        for name in ("clearance_m", "min_ooi_m2", "straight_margin", "wall_margin_m"):
            if not getattr(self, name) >= 0:
                raise UivnavError(f"expert {name} must be ≥ 0, got {getattr(self, name)!r}")
        if not 0 <= self.turn_steps <= 100:
            raise UivnavError(f"expert turn_steps must be in 0..100, got {self.turn_steps!r}")
        if self.search not in SEARCH_MODES:
            raise UivnavError(f"expert search must be one of {SEARCH_MODES}, got {self.search!r}")
        if not 0 < self.max_pitch_deg <= 60:
            raise UivnavError(f"expert max_pitch_deg must be in (0, 60], got {self.max_pitch_deg}")
        step = self.max_pitch_step
        if isinstance(step, bool) or not isinstance(step, int) or not 1 <= step <= 3:
            raise UivnavError(
                f"expert max_pitch_step must be an integer in 1..3 classes, "
                f"got {self.max_pitch_step!r}"
            )
        if not 1 <= self.pixel_stride <= 16:
            raise UivnavError(f"expert pixel_stride must be in 1..16, got {self.pixel_stride}")


@dataclass(frozen=True)
class Decision:
    """The expert's choice and why: per-yaw-class OOI score (m²) and blocking distance (m)."""

    action: Action
    ooi_score: np.ndarray
    blocked_at_m: np.ndarray
    altitude_m: float | None
    pitch_rad: float
    reason: str
    clear_m: np.ndarray | None = None  # per yaw class: clearance along its bearing (confined)
    turning: int | None = None  # +1 / -1: turning in place left / right (confined)


class Expert:
    """Labels one frame: ``Expert(camera, config).label(depth, seg, pitch_rad) -> Action``."""

    def __init__(
        self,
        camera: CameraConfig | None = None,
        config: ExpertConfig | None = None,
        actions: ActionTable | None = None,
    ) -> None:
        self.camera = camera or CameraConfig()
        self.config = config or ExpertConfig()
        self.actions = actions or ActionTable()
        cfg = self.config
        self._rays: dict[tuple[int, int], tuple[CameraConfig, np.ndarray]] = {}
        self._paths = [self._path(c, cfg.turn_steps) for c in range(N_CLASSES)]
        # Safety is judged on the path that keeps turning: the manoeuvre the vehicle can hold.
        n_safe = int(math.ceil(cfg.danger_m / cfg.step_m)) + 1
        self._samples = [_resample(self._path(c, n_safe), SAMPLE_M) for c in range(N_CLASSES)]

    def label(
        self, depth: np.ndarray, seg: np.ndarray, pitch_rad: float | None = None, **state
    ) -> Action:
        """The yaw and pitch classes (and surge) for this frame (``pitch_rad``: vehicle pitch,
        if known; ``state``: :meth:`decide`'s ``speed_mps`` and ``turning``)."""
        return self.decide(depth, seg, pitch_rad, **state).action

    # --- geometry ------------------------------------------------------------------------------
    def _camera_rays(self, shape: tuple[int, int]) -> tuple[CameraConfig, np.ndarray]:
        """Rays for a frame of ``shape``: the configured camera, resized if the frame differs."""
        if shape not in self._rays:
            h, w = shape
            cam = self.camera
            if (cam.height, cam.width) != (h, w):
                cam = replace(cam, width=w, height=h)
            s = self.config.pixel_stride
            self._rays[shape] = (cam, cam.pixel_rays()[::s, ::s].reshape(-1, 3).astype(np.float64))
        return self._rays[shape]

    def _path(self, yaw_class: int, turn_steps: int) -> np.ndarray:
        """Polyline (N+1, 2) in (forward, left) metres from the vehicle: ``turn_steps`` steps of
        the class's turn, then straight on, ``look_ahead_m`` long."""
        cfg = self.config
        turn = self.actions.yaw_change_rad(yaw_class)  # CCW: left positive
        n = max(1, int(math.ceil(cfg.look_ahead_m / cfg.step_m)))
        k = np.minimum(np.arange(1, n + 1), turn_steps) * turn
        steps = cfg.step_m * np.stack([np.cos(k), np.sin(k)], axis=1)
        return np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])

    @staticmethod
    def _up_from_pitch(pitch_rad: float, tilt_deg: float) -> np.ndarray:
        e = pitch_rad - math.radians(tilt_deg)  # elevation of the optical axis
        return np.array([0.0, -math.cos(e), math.sin(e)])

    @staticmethod
    def _fit_up(points: np.ndarray) -> np.ndarray | None:
        """Unit normal (towards the camera) of the plane through ``points``, trimmed once."""
        keep = np.ones(len(points), bool)
        normal = None
        for _ in range(2):
            pts = points[keep]
            if len(pts) < MIN_GROUND_POINTS:
                return normal
            centre = pts.mean(axis=0)
            normal = np.linalg.svd(pts - centre, full_matrices=False)[2][-1]
            if normal @ centre > 0:  # the camera (origin) lies on the normal's side
                normal = -normal
            resid = np.abs((points - centre) @ normal)
            keep = resid <= max(3.0 * np.median(resid[keep]), 0.05)
        return normal

    # --- the decision --------------------------------------------------------------------------
    def decide(
        self,
        depth: np.ndarray,
        seg: np.ndarray,
        pitch_rad: float | None = None,
        *,
        speed_mps: float | None = None,
        turning: int | None = None,
        steered_pitch_rad: float | None = None,
    ) -> Decision:
        """Score every yaw candidate and choose yaw and pitch classes and the surge (see the
        module docstring). ``speed_mps``: the vehicle's forward speed now (None: cruise, the
        worst case); ``turning``: the previous decision's ``turning`` (a turn in place goes on
        the same way until the way ahead is clear); ``steered_pitch_rad``: the pitch the
        classes change, where it is not the body's (the standard frame's path angle)."""
        depth = np.asarray(depth, dtype=np.float64)
        seg = np.asarray(seg)
        if depth.ndim != 2 or seg.shape != depth.shape:
            raise UivnavError(
                f"expert needs depth and seg of one (H, W) shape, got {depth.shape} and {seg.shape}"
            )
        cfg = self.config
        cam, rays = self._camera_rays(depth.shape)
        s = cfg.pixel_stride
        d = depth[::s, ::s].reshape(-1)
        cls = seg[::s, ::s].reshape(-1)
        valid = np.isfinite(d) & (d > 0) & (d < 0.999 * cam.max_range_m)
        pts = rays * d[:, None]
        ground = valid & (cls != OBSTACLE)

        if pitch_rad is not None:
            up = self._up_from_pitch(float(pitch_rad), cam.tilt_down_deg)
        else:
            up = self._fit_up(pts[ground]) if ground.sum() >= MIN_GROUND_POINTS else None
            if up is None:
                up = self._up_from_pitch(0.0, cam.tilt_down_deg)
        axis = np.array([0.0, 0.0, 1.0])
        forward = axis - (axis @ up) * up
        forward /= max(np.linalg.norm(forward), 1e-9)
        left = np.cross(up, forward)
        pitch = (
            float(pitch_rad)
            if pitch_rad is not None
            else math.asin(float(np.clip(up[2], -1.0, 1.0))) + math.radians(cam.tilt_down_deg)
        )
        steered = pitch if steered_pitch_rad is None else float(steered_pitch_rad)
        up_h = pts @ up
        altitude = float(np.median(-up_h[ground])) if ground.sum() >= MIN_GROUND_POINTS else None

        plane = np.stack([pts @ forward, pts @ left], axis=1)
        ooi = valid & (cls == OOI)
        # Seabed area of a pixel: z-depth² / (fx·fy·|up·ray|) for rays with z = 1 (grazing
        # incidence capped at cos 0.1), times stride² pixels.
        up_ray = np.maximum(np.abs(rays @ up), 0.1 * np.linalg.norm(rays, axis=1))
        area = d**2 * (s * s) / (cam.fx * cam.fy * up_ray)
        height = up_h + (altitude if altitude is not None else 0.0)
        obstacle = valid & (cls == OBSTACLE)
        if altitude is not None:
            obstacle &= height > altitude - cfg.clearance_m

        scores = np.zeros(N_CLASSES)
        blocked = np.full(N_CLASSES, np.inf)
        obstacle_counts = np.zeros(N_CLASSES)
        for c, path in enumerate(self._paths):
            if ooi.any():
                dist, along = _to_polyline(plane[ooi], path)
                weight = np.exp(-0.5 * (dist / cfg.swath_m) ** 2 - along / cfg.range_scale_m)
                scores[c] = float(area[ooi] @ weight)
            if obstacle.any():
                samples, along = self._samples[c]
                gap2 = ((samples[:, None, :] - plane[obstacle][None, :, :]) ** 2).sum(-1)
                near = gap2 < cfg.corridor_m**2
                inside = near.any(axis=1)
                if inside.any():
                    blocked[c] = float(along[np.argmax(inside)])
                    obstacle_counts[c] = int(near.any(axis=0).sum())
        yaw, reason = self._choose_yaw(scores, blocked, obstacle_counts)
        if not cfg.confined:
            pitch_class = self._choose_pitch(altitude, steered, blocked[yaw] < cfg.danger_m)
            return Decision(Action(yaw, pitch_class), scores, blocked, altitude, pitch, reason)
        # confined water: the clearance along each class's bearing sets the surge
        walls = plane[obstacle]
        bearings = np.array([self.actions.yaw_change_rad(c) for c in range(N_CLASSES)])
        clear = _clearance(walls, bearings, cfg.wall_corridor_m, cam.max_range_m)
        u0 = self.speed_mps if speed_mps is None else max(0.0, float(speed_mps))
        straight = clear[CENTER_CLASS]
        surge, prev = None, turning
        if turning is None or straight >= cfg.resume_m:
            surge = next((s for s in SURGES if self._fits(u0, s, clear[yaw])), None)
            turning = None
        if surge is not None:
            pitch_class = self._choose_pitch(altitude, steered, blocked[yaw] < cfg.danger_m)
            if surge < 1.0:
                reason += f"; slow ({clear[yaw]:.1f} m clear)"
            action = Action(yaw, pitch_class, surge)
            return Decision(action, scores, blocked, altitude, pitch, reason, clear, None)
        if turning is None:  # a new turn in place, or one handed back and met again at once
            turning = prev if prev is not None else self._free_side(walls, cam.max_range_m)
        yaw = N_CLASSES - 1 if turning > 0 else 0
        pitch_class = self._choose_pitch(altitude, steered, False)
        side = "left" if turning > 0 else "right"
        reason = f"{straight:.1f} m clear ahead: stop and turn {side} in place"
        action = Action(yaw, pitch_class, 0.0)
        return Decision(action, scores, blocked, altitude, pitch, reason, clear, turning)

    @property
    def speed_mps(self) -> float:
        """Cruise speed: one step a control period."""
        return self.config.step_m / self.config.period_s

    def _fits(self, u0: float, surge: float, clear_m: float) -> bool:
        """Whether surge ``surge`` from speed ``u0`` stops within ``clear_m`` (see the module
        docstring): the period's run, the braking after it and the margin."""
        cfg = self.config
        run = stopping_run_m(u0, surge * self.speed_mps, cfg.period_s, cfg.surge_accel_mps2)
        return run + cfg.wall_margin_m <= clear_m

    def _free_side(self, walls: np.ndarray, far_m: float) -> int:
        """+1 (left) or -1 (right): the side whose bearings the camera sees have the longer
        free range on average (thin rays: the body-wide corridor would meet the same near
        corner on every bearing); a tie goes the search direction (left unless ``search =
        "right"``)."""
        cfg = self.config
        side = np.radians(SIDE_BEARINGS_DEG)
        left = _clearance(walls, side, SIDE_RAY_M, far_m).mean()
        right = _clearance(walls, -side, SIDE_RAY_M, far_m).mean()
        if abs(left - right) <= SIDE_TIE_M:
            return -1 if cfg.search == "right" else 1
        return 1 if left > right else -1

    def _choose_yaw(
        self, scores: np.ndarray, blocked: np.ndarray, counts: np.ndarray
    ) -> tuple[int, str]:
        cfg = self.config
        free = blocked >= cfg.danger_m
        by_turn = sorted(range(N_CLASSES), key=lambda c: (abs(c - CENTER_CLASS), -c))  # 3,4,2,…
        if not free.any():
            best = blocked.max()
            far = [c for c in range(N_CLASSES) if blocked[c] >= best - BLOCK_TIE_M]
            c = max(far, key=lambda c: (abs(c - CENTER_CLASS), -counts[c], c))
            return c, "every path blocked: the one blocked furthest away, climbing"
        top = scores[free].max()
        if top < cfg.min_ooi_m2:
            if cfg.search == "straight":
                return next(c for c in by_turn if free[c]), "no OOI in view: straight on"
            order = range(N_CLASSES - 1, -1, -1) if cfg.search == "left" else range(N_CLASSES)
            return next(c for c in order if free[c]), f"no OOI in view: sweeping {cfg.search}"
        good = [c for c in by_turn if free[c] and scores[c] >= (1.0 - cfg.straight_margin) * top]
        return good[0], "towards the most OOI area"

    def _choose_pitch(self, altitude: float | None, pitch: float, blocked: bool) -> int:
        cfg = self.config
        limit = math.radians(cfg.max_pitch_deg)
        if blocked:
            target = limit
        elif altitude is None:
            target = 0.0
        else:
            error = cfg.target_altitude_m - altitude
            target = float(np.clip(math.atan2(error, cfg.climb_steps * cfg.step_m), -limit, limit))
        chosen = self.actions.pitch_class_for(target - pitch)
        if blocked:
            return chosen
        step = cfg.max_pitch_step
        return int(np.clip(chosen, CENTER_CLASS - step, CENTER_CLASS + step))


def _clearance(points: np.ndarray, bearings: np.ndarray, half_width: float, far: float):
    """Per bearing (rad, CCW from ahead): the distance ahead of the nearest of ``points``
    (M, 2: forward, left metres) inside a corridor ``±half_width`` along it; ``far`` if none."""
    out = np.full(len(bearings), float(far))
    if not len(points):
        return out
    c, s = np.cos(bearings), np.sin(bearings)
    along = points[:, :1] * c[None] + points[:, 1:2] * s[None]
    side = points[:, 1:2] * c[None] - points[:, :1] * s[None]
    inside = (along > 0) & (np.abs(side) <= half_width)
    near = np.where(inside, along, np.inf).min(axis=0)
    return np.minimum(out, near)


def _resample(path: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` metres along a polyline and their along-path distances."""
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    along = np.arange(0.0, length[-1] + 1e-9, spacing)
    pts = np.stack([np.interp(along, length, path[:, i]) for i in range(2)], axis=1)
    return pts, along


def _to_polyline(points: np.ndarray, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point (M, 2) to a polyline (N+1, 2) and the along-path distance there."""
    a, b = path[:-1], path[1:]
    seg = b - a
    length = np.linalg.norm(seg, axis=1)
    rel = points[:, None, :] - a[None, :, :]
    t = np.clip((rel * seg[None]).sum(-1) / np.maximum(length**2, 1e-12), 0.0, 1.0)
    diff = rel - t[..., None] * seg[None]
    dist2 = (diff**2).sum(-1)
    k = np.argmin(dist2, axis=1)
    rows = np.arange(len(points))
    start = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    return np.sqrt(dist2[rows, k]), start[k] + t[rows, k] * length[k]


# --- flying it ---------------------------------------------------------------------------------


@dataclass
class ExpertController:
    """The expert as a :class:`uivnav.sim.controller.Controller` (a reference, never UIVNav).

    Each step it labels the rendered frame's ground-truth depth and seg with the vehicle's
    pitch (its attitude sensor) and forward speed; it never uses the position. A turn in place
    goes on the same way from one step to the next (``Decision.turning``). :meth:`label` and
    :meth:`flown` split :meth:`act` for DAgger, where the policy flies and the expert labels:
    its memory then dead-reckons along what was flown. The survey altitude is the site's
    start altitude (what the operator set) unless ``use_site_altitude`` is False. With
    ``memory`` (the default) it scores paths by *new* OOI only: the same survey memory as the
    Navigator's (:mod:`uivnav.perception.memory`, dead reckoning from its commands and the
    attitude) turns OOI already imaged into background before it labels.
    """

    camera: CameraConfig = field(default_factory=CameraConfig)
    config: ExpertConfig = field(default_factory=ExpertConfig)
    use_site_altitude: bool = True
    memory: bool = True
    name: str = "expert"
    needs_frames: bool = True

    def __post_init__(self) -> None:
        self._expert = Expert(self.camera, self.config)
        self._memory = None
        self._turning: int | None = None

    def reset(self, prior, start, vehicle, rng) -> None:
        from uivnav.perception.memory import MemoryConfig, SurveyMemory

        cfg = replace(self.config, step_m=vehicle.step_length_m)
        if self.use_site_altitude:
            cfg = replace(cfg, target_altitude_m=float(prior.start.altitude_m))
        cfg = replace(cfg, period_s=vehicle.period_s, surge_accel_mps2=vehicle.surge_accel_mps2)
        self._expert = Expert(self.camera, cfg, vehicle.actions)
        self._turning = None
        self._memory = None
        if self.memory:
            mem = MemoryConfig.for_vehicle(vehicle)
            self._memory = SurveyMemory(mem, self.camera, vehicle.actions)

    def label(self, obs) -> Decision:
        """The expert's decision on this observation, OOI its memory holds as imaged drawn as
        background (call :meth:`flown` with the action flown before the next one)."""
        if obs.depth is None or obs.seg is None:
            raise UivnavError("the expert controller needs depth and seg frames in observations")
        seg = obs.seg
        if self._memory is not None:
            seen = self._memory.observe(obs.depth, seg, obs.attitude)
            seg = np.where(seen, 0, seg).astype(seg.dtype)
        decision = self._expert.decide(
            obs.depth,
            seg,
            obs.pose.pitch,
            speed_mps=obs.pose.surge_mps,
            turning=self._turning,
            steered_pitch_rad=obs.pose.steered_pitch,
        )
        self._turning = decision.turning
        return decision

    def flown(self, action: Action) -> None:
        """The action flown this period (the memory dead-reckons along it)."""
        if self._memory is not None:
            self._memory.command(action)

    def act(self, obs) -> Action:
        action = self.label(obs).action
        self.flown(action)
        return action

    def done(self) -> bool:
        return False


def expert_controller(ctx) -> ExpertController:
    """The benchmark's ``expert`` method (:class:`uivnav.evaluate.benchmark.MethodContext`)."""
    return ExpertController(camera=ctx.camera)


# --- labelling a dataset -----------------------------------------------------------------------


@dataclass(frozen=True)
class AutolabelConfig:
    """``uivnav autolabel``: label every frame of a dataset with the expert (resumable).

    The camera is the default one at the frames' size and range (frames.csv ``width``,
    ``height``, ``max_range_m``); the vehicle pitch comes from frames.csv ``pitch_deg`` (the
    attitude when the frame was taken) unless ``use_attitude`` is False, when the expert
    estimates it from the seabed.
    """

    dataset: str = "data/perception"  # the dataset folder
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    # take the pitch from frames.csv pitch_deg (--no-attitude: estimate it from the seabed)
    use_attitude: bool = True
    batch: int = 64  # frames labelled per batch
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        if not 1 <= self.batch <= 100000:
            raise UivnavError(f"autolabel batch must be in 1..100000, got {self.batch}")


def autolabel(cfg: AutolabelConfig) -> dict:
    """Append an ``expert`` label for every frame the expert has not labelled yet.

    Labels are appended ``batch`` at a time (each append atomic), so an interrupted run loses
    at most one batch of work and a rerun continues. Unreadable frames are skipped and
    reported. Returns counts and the problems met.
    """
    from tqdm import tqdm

    from uivnav.label.frames import as_float, load_depth, load_seg, open_dataset
    from uivnav.label.labels import EXPERT_ANNOTATOR, LABELS_FILE, LabelStore, make_label

    ds = open_dataset(cfg.dataset, need=("depth", "seg"))
    store = LabelStore(ds.root / LABELS_FILE)
    done = store.labels(EXPERT_ANNOTATOR)
    todo = [f for f in ds.frame_ids if f not in done]
    first = ds.columns[ds.frame_ids[0]]
    width, height = as_float(first.get("width")), as_float(first.get("height"))
    camera = cfg.camera
    if width and height:
        camera = replace(camera, width=int(width), height=int(height))
    if ds.max_depth_m:
        camera = replace(camera, max_range_m=ds.max_depth_m)
    expert = Expert(camera, cfg.expert)
    problems = list(ds.problems)
    pending = []
    labelled = 0
    for fid in tqdm(todo, desc="autolabel", unit="frame", disable=not cfg.progress):
        try:
            depth, seg = load_depth(ds, fid), load_seg(ds, fid)
        except UivnavError as exc:
            problems.append(f"frame {fid}: skipped ({exc})")
            continue
        pitch_deg = as_float(ds.columns[fid].get("pitch_deg")) if cfg.use_attitude else None
        pitch = None if pitch_deg is None else math.radians(pitch_deg)
        action = expert.label(depth, seg, pitch)
        pending.append(
            make_label(fid, action.yaw_class, action.pitch_class, "expert", EXPERT_ANNOTATOR)
        )
        if len(pending) >= cfg.batch:
            store.append(pending)
            labelled += len(pending)
            pending = []
    if pending:
        store.append(pending)
        labelled += len(pending)
    return {
        "frames": len(ds.frame_ids),
        "labelled": labelled,
        "already": len(ds.frame_ids) - len(todo),
        "problems": problems,
        "labels_file": str(store.path),
    }
