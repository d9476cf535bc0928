"""``uivnav scenarios`` and ``uivnav render``: the simulator's sites and camera."""

from __future__ import annotations

from dataclasses import dataclass

from uivnav.cli.options import Command, Opt, csv_or_none
from uivnav.errors import UivnavError


@dataclass(frozen=True)
class ScenariosArgs:
    """``uivnav scenarios [--show NAME [--export DIR]]``."""

    show: str | None = None  # print one scenario's details
    export: str | None = None  # with --show: write it as a site-map file into this folder


def _scenarios(args: ScenariosArgs) -> int:
    from uivnav.sim.scenarios import SCENARIOS, scenario
    from uivnav.sim.world import OOI, save_site

    if args.show is None:
        if args.export:
            raise UivnavError("--export needs --show NAME (the scenario to export)")
        for s in SCENARIOS.values():
            print(f"{s.name:20s} {s.ooi:7s} {s.description}")
        return 0
    site = scenario(args.show)
    print(
        f"{site.name}: {site.width_m:g} m × {site.height_m:g} m at {site.resolution_m} m, "
        f"ooi {site.ooi} ({100 * site.area_share(OOI):.1f}% of the free area), start {site.start}"
    )
    if args.export:
        print(f"wrote {save_site(site, args.export)}")
    return 0


@dataclass(frozen=True)
class RenderArgs:
    """``uivnav render``: where, how many frames, the water and the camera."""

    out: str  # output folder
    scenario: str | None = None  # a benchmark scenario (see uivnav scenarios)
    world: str | None = None  # a site-map YAML file (instead of --scenario)
    frames: int = 4  # frames to render
    step: float = 1.0  # metres between frames
    water: str = "coastal_1C"  # water type (Jerlov class, e.g. coastal_3C)
    seed: int = 0  # scene detail and sensor-noise seed
    width: int = 160  # image width, px
    height: int = 120  # image height, px
    start: tuple[float, ...] | None = None  # start pose instead of the site's: X,Y,HEADING,ALT
    noise: bool = True  # sensor noise

    def __post_init__(self) -> None:
        if (self.scenario is None) == (self.world is None):
            raise UivnavError("give one of --scenario NAME or --world FILE")
        if self.start is not None and len(self.start) != 4:
            raise UivnavError(f"--start must be X,Y,HEADING,ALT numbers, got {self.start!r}")


def _render_options():
    return {RenderArgs: {"start": Opt(type=csv_or_none(float, "X,Y,HEADING,ALT"))}}


def _render(args: RenderArgs) -> int:
    from pathlib import Path

    from uivnav.sim.camera import CameraConfig
    from uivnav.sim.render import RenderJob, render_job
    from uivnav.sim.scenarios import scenario
    from uivnav.sim.world import StartPose, load_site

    site = scenario(args.scenario) if args.scenario else load_site(args.world)
    if args.start:
        site = site.with_start(StartPose(*args.start))
    job = RenderJob(
        site=site, out=Path(args.out), frames=args.frames, water=args.water, seed=args.seed,
        camera=CameraConfig(width=args.width, height=args.height), step_m=args.step,
        noise=args.noise,
    )  # fmt: skip
    paths = render_job(job)
    print(f"wrote {len(paths)} files to {args.out} (panel/, rgb/, depth/, seg/, topdown.png)")
    return 0


COMMANDS = (
    Command(
        "scenarios",
        "list the benchmark scenarios (or export one)",
        lambda: ScenariosArgs,
        _scenarios,
    ),
    Command(
        "render",
        "render camera frames (RGB, depth, seg) along a short path, and a top-down map",
        lambda: RenderArgs,
        _render,
        description="Render FRAMES frames one STEP metre apart along the start heading "
        "(stopping short of obstacles and the site edge) into OUT/rgb, OUT/depth (16-bit mm), "
        "OUT/seg, OUT/panel (RGB | depth | seg side by side) and OUT/topdown.png. Example: "
        "uivnav render --scenario rock_reef --out runs/render --water coastal_3C",
        options=_render_options,
    ),
)
