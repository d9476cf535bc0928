"""The one closed-loop loop: fly a controller over a site and score it.

Every method (baselines, expert, learned Navigator) and DAgger fly through :func:`fly`, so they
share the vehicle model, the stopping rules and the metrics code: the survey protocol of
docs/design.md (one distance budget, no stop at the map edge, a run far beyond it is ``lost``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uivnav.errors import UivnavError, require_budget
from uivnav.sensors import Attitude
from uivnav.sim.camera import CameraConfig
from uivnav.sim.controller import Controller, Observation, prior_knowledge
from uivnav.sim.metrics import MetricsAccumulator, pitch_metrics
from uivnav.sim.vehicle import VehicleConfig, start_pose, step
from uivnav.sim.world import SiteMap

TERMINATIONS = ("collision", "lost", "budget", "done", "max_steps")
DEFAULT_MAX_STEPS = 20000
LOST_OUTSIDE_M = 20.0  # a run this far beyond the site map ends as lost


@dataclass
class RunResult:
    """A flown run: poses (S+1)×5 (x, y, z, heading, pitch), swept path M×3, actions S×2 and
    its coverage curve K×2 (ground track flown, OOI imaged share); ``surge`` S: each action's
    surge command (fraction of cruise speed)."""

    site: str
    method: str
    seed: int
    poses: np.ndarray
    path: np.ndarray
    actions: np.ndarray
    metrics: dict
    termination: str
    curve: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    frames: list | None = field(default=None, repr=False)
    surge: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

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
    sonar=None,
) -> RunResult:
    """Fly ``controller`` from the site's start pose until it collides, has flown ``budget_m``
    metres of ground track, is more than :data:`LOST_OUTSIDE_M` beyond the site map (``lost``: the
    rest of the budget counts as flown over sand), says it is done, or reaches ``max_steps``.

    The controller is reset with :func:`prior_knowledge` (OOI hidden), the start pose, the
    vehicle config and its own generator drawn from ``seed``. Frames are rendered (with
    ``renderer`` or a new :class:`uivnav.sim.render.Renderer`) only when the controller needs
    them or ``record_frames`` is set. An action returned after the controller reports done is
    not flown. ``sonar`` (a :class:`uivnav.sim.sonar.SonarConfig`) mounts a forward sonar whose
    reading goes into each observation. A controller with a ``shield_interventions`` counter
    (the Navigator's safety layer) has it reported in the metrics; the surge of every action is
    kept in ``RunResult.surge``.
    """
    camera = camera or CameraConfig()
    vehicle = vehicle or VehicleConfig()
    if budget_m is not None:
        require_budget(budget_m)
    if max_steps is None:
        if budget_m is None:
            max_steps = DEFAULT_MAX_STEPS
        else:
            shortest = vehicle.step_length_m * math.cos(math.radians(vehicle.max_pitch_deg))
            drift = vehicle.drift
            shortest *= 1.0 - drift.speed_error
            shortest = max(shortest - drift.current_mps * vehicle.period_s, 0.25 * shortest)
            # twice the periods a cruise needs: stops and turns in place fly short periods
            max_steps = 2 * int(math.ceil(budget_m / shortest)) + 10
    if max_steps < 1:
        raise UivnavError(f"max_steps must be at least 1, got {max_steps}")
    ctrl_seq, render_seq, drift_seq, sonar_seq = np.random.SeedSequence(seed).spawn(4)
    render_rng = np.random.default_rng(render_seq)
    drift = vehicle.drift.draw(np.random.default_rng(drift_seq)) if vehicle.drift.active else None
    if sonar is not None:
        from uivnav.sim.sonar import Sonar

        sonar = Sonar(site, sonar, np.random.default_rng(sonar_seq))
    pose = start_pose(site)
    controller.reset(prior_knowledge(site), pose, vehicle, np.random.default_rng(ctrl_seq))
    render = controller.needs_frames or record_frames
    if render and renderer is None:
        from uivnav.sim.render import Renderer

        kwargs = {} if water is None else {"water": water}
        renderer = Renderer(site, camera, seed=seed, **kwargs)
    metrics = MetricsAccumulator(site, camera, usable_range_m, budget_m)
    metrics.look(pose)
    poses, paths, actions, frames = (
        [pose.as_array()],
        [np.array([[pose.x, pose.y, pose.z]])],
        [],
        [],
    )
    distance = 0.0
    surges: list[float] = []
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
            Attitude(pose.heading, pose.pitch),
            None if sonar is None else sonar.measure(pose),
        )
        action = controller.act(obs)
        if controller.done():
            termination = "done"
            break
        result = step(site, pose, action, vehicle, drift)
        metrics.add(result)
        actions.append(action.as_array())
        surges.append(action.surge)
        paths.append(result.path[1:])
        pose = result.pose
        poses.append(pose.as_array())
        distance += result.distance_m
        if result.collided:
            termination = "collision"
            break
        if site.distance_outside(pose.x, pose.y) > LOST_OUTSIDE_M:
            termination = "lost"
            break
        if budget_m is not None and distance >= budget_m:
            termination = "budget"
            break
    poses, actions = np.array(poses), np.array(actions, dtype=np.int64).reshape(-1, 2)
    return RunResult(
        site=site.name,
        method=getattr(controller, "name", type(controller).__name__),
        seed=int(seed),
        poses=poses,
        path=np.vstack(paths),
        actions=actions,
        metrics={
            **metrics.summary(),
            **pitch_metrics(actions, poses),
            "shield_interventions": getattr(controller, "shield_interventions", None),
        },
        termination=termination,
        curve=_closed_curve(metrics.curve, termination, budget_m),
        frames=frames if record_frames else None,
        surge=np.array(surges, dtype=np.float64),
    )


def _closed_curve(curve: np.ndarray, termination: str, budget_m: float | None) -> np.ndarray:
    """A lost run's curve goes on flat to the budget (the rest of it is flown over sand)."""
    if termination == "lost" and budget_m is not None and len(curve) and curve[-1, 0] < budget_m:
        curve = np.vstack([curve, [budget_m, curve[-1, 1]]])
    return curve
