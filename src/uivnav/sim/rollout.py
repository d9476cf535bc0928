"""The one closed-loop loop: fly a controller over a site and score it.

Every method (baselines, expert, learned Navigator) and DAgger fly through :func:`fly`, so they
share the vehicle model, the stopping rules and the metrics code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.controller import Controller, Observation, prior_knowledge
from uivnav.sim.metrics import MetricsAccumulator
from uivnav.sim.vehicle import VehicleConfig, start_pose, step
from uivnav.sim.world import SiteMap

TERMINATIONS = ("collision", "out_of_site", "budget", "done", "max_steps")
DEFAULT_MAX_STEPS = 20000


@dataclass
class RunResult:
    """A flown run: poses (S+1)×5 (x, y, z, heading, pitch), swept path M×3, actions S×2."""

    site: str
    method: str
    seed: int
    poses: np.ndarray
    path: np.ndarray
    actions: np.ndarray
    metrics: dict
    termination: str
    frames: list | None = field(default=None, repr=False)

    @property
    def steps(self) -> int:
        return len(self.actions)


def fly(
    site: SiteMap,
    controller: Controller,
    *,
    camera: CameraConfig | None = None,
    vehicle: VehicleConfig | None = None,
    water=None,
    budget_m: float | None = None,
    seed: int = 0,
    renderer=None,
    record_frames: bool = False,
    max_steps: int | None = None,
    usable_range_m: float = 10.0,
) -> RunResult:
    """Fly ``controller`` from the site's start pose until it collides, leaves the site, has
    flown ``budget_m`` metres of ground track, says it is done, or reaches ``max_steps``.

    The controller is reset with :func:`prior_knowledge` (OOI hidden), the start pose, the
    vehicle config and its own generator drawn from ``seed``. Frames are rendered (with
    ``renderer`` or a new :class:`uivnav.sim.render.Renderer`) only when the controller needs
    them or ``record_frames`` is set. An action returned after the controller reports done is
    not flown.
    """
    camera = camera or CameraConfig()
    vehicle = vehicle or VehicleConfig()
    if budget_m is not None and not budget_m > 0:
        raise UivnavError(f"budget_m must be positive, got {budget_m!r}")
    if max_steps is None:
        if budget_m is None:
            max_steps = DEFAULT_MAX_STEPS
        else:
            shortest = vehicle.step_length_m * math.cos(math.radians(vehicle.max_pitch_deg))
            max_steps = int(math.ceil(budget_m / shortest)) + 10
    if max_steps < 1:
        raise UivnavError(f"max_steps must be at least 1, got {max_steps}")
    ctrl_seq, render_seq = np.random.SeedSequence(seed).spawn(2)
    render_rng = np.random.default_rng(render_seq)
    pose = start_pose(site)
    controller.reset(prior_knowledge(site), pose, vehicle, np.random.default_rng(ctrl_seq))
    render = controller.needs_frames or record_frames
    if render and renderer is None:
        from uivnav.sim.render import Renderer

        kwargs = {} if water is None else {"water": water}
        renderer = Renderer(site, camera, seed=seed, **kwargs)
    metrics = MetricsAccumulator(site, camera, usable_range_m)
    metrics.look(pose)
    poses, paths, actions, frames = (
        [pose.as_array()],
        [np.array([[pose.x, pose.y, pose.z]])],
        [],
        [],
    )
    distance = 0.0
    termination = "max_steps"
    for i in range(max_steps):
        frame = renderer.render(pose, render_rng) if render else None
        if record_frames:
            frames.append(frame)
        obs = Observation(
            pose,
            i,
            distance,
            None if frame is None else frame.rgb,
            None if frame is None else frame.depth,
            None if frame is None else frame.seg,
        )
        action = controller.act(obs)
        if controller.done():
            termination = "done"
            break
        result = step(site, pose, action, vehicle)
        metrics.add(result)
        actions.append(action.as_array())
        paths.append(result.path[1:])
        pose = result.pose
        poses.append(pose.as_array())
        distance += result.distance_m
        if result.collided:
            termination = "collision"
            break
        if result.out_of_site:
            termination = "out_of_site"
            break
        if budget_m is not None and distance >= budget_m:
            termination = "budget"
            break
    return RunResult(
        site=site.name,
        method=getattr(controller, "name", type(controller).__name__),
        seed=int(seed),
        poses=np.array(poses),
        path=np.vstack(paths),
        actions=np.array(actions, dtype=np.int64).reshape(-1, 2),
        metrics=metrics.summary(),
        termination=termination,
        frames=frames if record_frames else None,
    )
