"""The Navigator as simulator controllers: ``uivnav`` (trained nets on rendered RGB),
``uivnav-area`` (the same given the survey area), ``uivnav-paper`` (the paper's policy alone) and
``uivnav-gt-ir`` (ground-truth IR into the policy, an ablation), which the benchmark registers by
name, and the check that the shipped models are there to fly."""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

from uivnav.actions import Action
from uivnav.errors import UivnavError
from uivnav.perception.memory import MemoryConfig, SurveyMemory
from uivnav.policy.meta import DecisionRule
from uivnav.policy.navigator import MODELS_DIR, Navigator, read_manifest
from uivnav.policy.onnx_policy import PolicySession
from uivnav.policy.shield import Shield, ShieldConfig

log = logging.getLogger(__name__)


class NavigatorController:
    """The Navigator as a simulator :class:`~uivnav.sim.controller.Controller`.

    ``uivnav``: the trained nets see ``obs.rgb``. ``uivnav-gt-ir`` (an ablation): a
    ground-truth perception passes ``obs.depth``/``obs.seg`` through, skipping the nets. With
    ``survey_area`` the memory is given the site's boundary as its survey box each run (what an
    operator passes to ``uivnav deploy --survey-box-m``).
    """

    needs_frames = True

    def __init__(
        self, navigator: Navigator, name: str | None = None, survey_area: bool = False
    ) -> None:
        self.navigator = navigator
        gt = getattr(navigator.perception, "needs_truth", False)
        self.name = name or ("uivnav-gt-ir" if gt else "uivnav")
        self.survey_area = survey_area

    @classmethod
    def ground_truth_ir(
        cls, policy: PolicySession | str | Path, decision: DecisionRule | None = None
    ) -> NavigatorController:
        """The ``uivnav-gt-ir`` controller: ground-truth IR into the policy."""
        from uivnav.perception.infer import Perception

        session = policy if isinstance(policy, PolicySession) else PolicySession(policy)
        ir = session.meta.ir
        perception = Perception.ground_truth(ir.max_depth_m, ir.cmap)
        return cls(Navigator(perception, session, decision), "uivnav-gt-ir")

    def reset(self, prior, start, vehicle, rng) -> None:
        if vehicle.actions != self.navigator.actions:
            log.warning(
                "the vehicle's action table %s differs from the policy's %s",
                vehicle.actions.to_dict(),
                self.navigator.actions.to_dict(),
            )
        if self.navigator.shield is not None:
            self.navigator.shield.reset(vehicle)
        memory = self.navigator.memory
        if self.survey_area and memory is not None:
            box = survey_box(prior, start)
            config = replace(memory.config, survey_box_m=box)
            self.navigator.memory = SurveyMemory(config, memory.camera, memory.dr.actions)
        self.navigator.reset()

    @property
    def shield_interventions(self) -> int | None:
        """The safety layer's interventions this run (None: flown without one)."""
        shield = self.navigator.shield
        return None if shield is None else shield.interventions

    def act(self, obs) -> Action:
        return self.navigator.act(
            obs.rgb, (obs.depth, obs.seg), attitude=obs.attitude, sonar_m=obs.sonar_m
        )

    def done(self) -> bool:
        return False


# --- benchmark methods (uivnav.evaluate.benchmark registers these by name) ----------------------


def check_shipped_models(models_dir: str | None = None) -> str | None:
    """None when the shipped policy can be flown, else why not."""
    try:
        root, manifest = read_manifest(models_dir or MODELS_DIR)
    except UivnavError as exc:
        return str(exc)
    policy = root / manifest["policy"]
    return None if policy.is_file() else f"policy model {str(policy)!r} is missing"


def deployed_navigator(
    ooi: str = "oyster", camera=None, vehicle=None, models_dir: str | None = None
) -> Navigator:
    """What ``uivnav deploy`` flies by default and the benchmark's ``uivnav``: the shipped nets
    and policy with the survey memory and the safety layer (:mod:`uivnav.policy.shield`)."""
    from uivnav.sim.camera import CameraConfig
    from uivnav.sim.vehicle import VehicleConfig

    camera, vehicle = camera or CameraConfig(), vehicle or VehicleConfig()
    nav = Navigator.default(ooi, models_dir=models_dir or MODELS_DIR)
    nav.memory = survey_memory(camera, vehicle)
    nav.shield = Shield(ShieldConfig(camera=camera), vehicle)
    nav.reset()
    return nav


def uivnav_controller(ctx) -> NavigatorController:
    """``uivnav``: :func:`deployed_navigator` for the site's OOI on rendered RGB."""
    nav = deployed_navigator(ctx.site.ooi, ctx.camera, ctx.vehicle, ctx.models_dir)
    return NavigatorController(nav, "uivnav")


def area_controller(ctx) -> NavigatorController:
    """``uivnav-area``: ``uivnav`` given the site's boundary as its survey area, as BCD is."""
    nav = deployed_navigator(ctx.site.ooi, ctx.camera, ctx.vehicle, ctx.models_dir)
    return NavigatorController(nav, "uivnav-area", survey_area=True)


def survey_box(site, start) -> tuple[float, float, float, float]:
    """The site's boundary as a survey box: west, south, east, north edges in metres east and
    north of the start."""
    return (-start.x, -start.y, site.width_m - start.x, site.height_m - start.y)


def paper_controller(ctx) -> NavigatorController:
    """``uivnav-paper``: the paper's method alone (no memory), an ablation beside ``uivnav``."""
    nav = Navigator.default(ctx.site.ooi, models_dir=ctx.models_dir or MODELS_DIR)
    return NavigatorController(nav, "uivnav-paper")


def survey_memory(camera, vehicle) -> SurveyMemory:
    """The memory for this camera and vehicle (its nominal step, surge and turn limits)."""
    return SurveyMemory(MemoryConfig.for_vehicle(vehicle), camera, vehicle.actions)


def gt_ir_controller(ctx) -> NavigatorController:
    """``uivnav-gt-ir``: the shipped policy on ground-truth IR (an ablation)."""
    root, manifest = read_manifest(ctx.models_dir or MODELS_DIR)
    return NavigatorController.ground_truth_ir(root / manifest["policy"])
