"""Evaluation commands: ``benchmark``, ``survey`` and ``reproduce`` (the whole pipeline)."""

from __future__ import annotations

from uivnav.cli.options import Command, Opt, csv
from uivnav.errors import UivnavError


def _benchmark_config():
    from uivnav.evaluate.benchmark import BenchmarkConfig

    return BenchmarkConfig


def _benchmark_options():
    from uivnav.evaluate.benchmark import BenchmarkConfig

    return {
        BenchmarkConfig: {
            "scenarios": Opt(name="scenario", type=tuple[str, ...], default=()),
            "worlds": Opt(name="world", type=tuple[str, ...], default=()),
            "methods": Opt(type=csv(str), default=(), metavar="bcd,bb,..."),
        }
    }


def _benchmark(cfg) -> int:
    from uivnav.evaluate.benchmark import run_benchmark

    summary = run_benchmark(cfg)
    for method, h in summary["headline"].items():
        ratio = h["ooi_fraction_vs_bcd"]
        print(f"{method:14s} OOI fraction {ratio:.2f}× BCD's" if ratio is not None else method)
    print(f"wrote {cfg.out}/metrics.csv, summary.json, report.md and plots")
    return 0


def _survey_config():
    from uivnav.evaluate.survey import SurveyConfig

    return SurveyConfig


def _survey_options():
    from uivnav.evaluate.survey import SurveyConfig

    return {
        SurveyConfig: {
            "scenario": Opt(
                type=str | None,
                default=None,
                help="a benchmark scenario (default: e_shape, unless --world is given)",
            )
        }
    }


def _survey(cfg) -> int:
    from dataclasses import replace

    from uivnav.evaluate.survey import survey

    if cfg.scenario is not None and cfg.world is not None:
        raise UivnavError("give --scenario NAME or --world FILE, not both")
    if cfg.scenario is None and cfg.world is None:
        cfg = replace(cfg, scenario="e_shape")
    m = survey(cfg)
    budget = f" of a {m['budget_m']:.0f} m budget" if m["budget_m"] else ""
    fraction, imaged = m["ooi_fraction"], m["ooi_imaged_share"]
    print(
        f"{m['controller']} on {m['site']}: {m['path_length_m']:.1f} m flown{budget}, "
        f"{m['ooi_distance_m']:.1f} m over OOI (OOI fraction "
        f"{'–' if fraction is None else f'{100 * fraction:.1f}%'}), OOI imaged "
        f"{'–' if imaged is None else f'{100 * imaged:.1f}%'}, collisions {m['collisions']}, "
        f"ended by {m['termination']}; wrote {cfg.out}/trajectory.png, metrics.json"
        + (f", {cfg.video}" if cfg.video else "")
    )
    return 0


def _reproduce_config():
    from uivnav.evaluate.reproduce import ReproduceConfig

    return ReproduceConfig


def _reproduce(cfg) -> int:
    from uivnav.evaluate.reproduce import reproduce

    print(f"wrote {reproduce(cfg)['report']}")
    return 0


COMMANDS = (
    Command(
        "benchmark",
        "fly every method on every site and seed; write metrics, summary, report, plots",
        _benchmark_config,
        _benchmark,
        description="Fly each method on each site for SEEDS seeds and write OUT/metrics.csv, "
        "summary.json, report.md and plots. No --scenario, --world, --generated or --tanks: "
        "the six benchmark scenarios; no --methods: every available method.",
        options=_benchmark_options,
        record="command",
    ),
    Command(
        "survey",
        "fly one controller over a site: trajectory map, metrics, optional video",
        _survey_config,
        _survey,
        description="Fly CONTROLLER (a benchmark method: uivnav, uivnav-gt-ir, expert, bcd, bb, "
        "random) over a scenario or a site-map file and write OUT/trajectory.png and "
        "OUT/metrics.json; with --video FILE (.gif or .mp4) also an animation of the camera "
        "frame, the IR and the map with the trajectory so far.",
        options=_survey_options,
    ),
    Command(
        "reproduce",
        "the whole paper pipeline, stage by stage (resumable), then the benchmark",
        _reproduce_config,
        _reproduce,
        description="Datasets → depth and segmentation nets → IR → expert labels → behaviour "
        "cloning → DAgger → models → benchmark, each stage skipped when its outputs match its "
        "inputs. quick fits 2 CPU cores; paper uses the paper's sizes (ResNet-50; use a GPU).",
        record="command",
    ),
)
