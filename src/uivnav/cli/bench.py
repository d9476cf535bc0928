"""``uivnav bench render|perception|pipeline``: the speed benchmarks (docs/performance.md).

Each prints its result as JSON (and writes it to ``--json FILE``); the heavy modules are
imported only when a target runs, so ``uivnav --help`` stays fast.
"""

from __future__ import annotations

import dataclasses
import functools
import json

from uivnav.cli.options import Command, Opt, csv


@functools.cache
def _args(module: str, name: str):
    """``--json FILE`` and the recorded command line around the benchmark's config."""
    import importlib

    cls = getattr(importlib.import_module(f"uivnav.bench.{module}"), name)
    return dataclasses.make_dataclass(
        f"{name}Args",
        [
            ("bench", cls),
            ("json", str | None, dataclasses.field(default=None)),
            ("command", str, dataclasses.field(default="")),
        ],
        frozen=True,
    )


_JSON = Opt(help="also write the result to this JSON file")


def _command(module: str, name: str, run_name: str, target: str, **kw) -> Command:
    more = kw.pop("more", dict)

    def options():
        return {_args(module, name): {"json": _JSON}, **more()}

    def run(args) -> int:
        import importlib

        from uivnav.bench.timing import write_result

        result = getattr(importlib.import_module(f"uivnav.bench.{module}"), run_name)(args.bench)
        if target != "render":
            result = {**result, "command": args.command}
        indent = None if target == "render" else 2
        print(json.dumps(write_result(result, args.json), indent=indent))
        return 0

    return Command(
        f"bench {target}",
        kw.pop("help"),
        lambda: _args(module, name),
        run,
        options=options,
        record="command",
        **kw,
    )


def _pipeline_options():
    from uivnav.bench.pipeline import PipelineBench

    return {PipelineBench: {"backbones": Opt(type=csv(str), metavar="default,resnet50,...")}}


COMMANDS = (
    _command(
        "render",
        "RenderBench",
        "bench_render",
        "render",
        help="frames/s of RGB + depth + seg rendering over grid_world",
        description="Render a fixed flight over grid_world (after a warm-up) and report "
        "render_fps = 1 / median frame time, with RGB, depth, seg and sensor noise.",
    ),
    _command(
        "perception",
        "PerceptionBench",
        "bench_perception",
        "perception",
        help="ms per 160×120 frame of depth + seg (ONNX Runtime) and of the IR",
        description="Time depth + segmentation through ONNX Runtime and Algorithm 1 per frame, "
        "after a warm-up; report median, p90 and min milliseconds. Without models, freshly "
        "initialised nets of --preset are timed (speed does not depend on the weights; the "
        "JSON says 'weights': 'random-init'; making them needs the train extra).",
    ),
    _command(
        "pipeline",
        "PipelineBench",
        "bench_pipeline",
        "pipeline",
        help="latency of one RGB frame → depth + seg → IR → policy → action",
        description="Time the Navigator on 160×120 frames with ONNX Runtime: pipeline_ms "
        "(median), pipeline_p90_ms, pipeline_hz for the default backbone (top-level keys) and "
        "for every backbone asked for (by_backbone). Uses the shipped models when "
        "src/uivnav/models/manifest.json exists, else random-init nets (same speed; making "
        "random-init nets needs the train extra).",
        more=_pipeline_options,
    ),
)
