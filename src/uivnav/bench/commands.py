"""``uivnav bench render|perception|pipeline``: the speed benchmarks' sub-commands.

Each prints its result as JSON (and writes it to ``--json FILE``); the heavy modules are
imported only when a target runs, so ``uivnav --help`` stays fast.
"""

from __future__ import annotations

import json
import shlex


def add_bench(sub) -> None:
    """Register ``bench`` and its three targets on the ``uivnav`` sub-parsers ``sub``."""
    p = sub.add_parser("bench", help="speed benchmarks (render, perception, pipeline) as JSON")
    targets = p.add_subparsers(dest="target", required=True, metavar="TARGET")
    for add in (_render, _perception, _pipeline):
        add(targets)


def _timing_args(p, frames: int, threads: int | None = None, threads_help: str = "") -> None:
    """The options every per-frame speed benchmark shares."""
    p.add_argument("--json", help="also write the result to this JSON file")
    p.add_argument("--frames", type=int, default=frames, help=f"timed frames (default {frames})")
    p.add_argument("--warmup", type=int, default=20, help="untimed frames first (default 20)")
    if threads is not None:
        p.add_argument("--threads", type=int, default=threads, help=threads_help)
    p.add_argument("--width", type=int, default=160, help="frame width (px, default 160)")
    p.add_argument("--height", type=int, default=120, help="frame height (px, default 120)")


def _command(args) -> str:
    """The command line of a bench run, rebuilt from the parsed arguments."""
    parts = ["uivnav", "bench", args.target]
    for key, value in vars(args).items():
        if key in ("func", "command", "target") or value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        parts += [flag] if value is True else [flag, str(value)]
    return shlex.join(parts)


def _finish(result: dict, args, indent: int | None = 2) -> int:
    from uivnav.bench.timing import write_result

    print(json.dumps(write_result(result, args.json), indent=indent))
    return 0


def _render(targets) -> None:
    p = targets.add_parser(
        "render",
        help="frames/s of RGB + depth + seg rendering over grid_world",
        description="Render a fixed flight over grid_world (after a warm-up) and report "
        "render_fps = 1 / median frame time, with RGB, depth, seg and sensor noise.",
    )
    _timing_args(p, frames=300)
    p.set_defaults(func=_run_render)


def _run_render(args) -> int:
    from uivnav.bench.render import RenderBench, bench_render

    cfg = RenderBench(frames=args.frames, warmup=args.warmup, width=args.width, height=args.height)
    return _finish(bench_render(cfg), args, indent=None)


def _perception(targets) -> None:
    p = targets.add_parser(
        "perception",
        help="ms per 160×120 frame of depth + seg (ONNX Runtime) and of the IR",
        description="Time depth + segmentation through ONNX Runtime and Algorithm 1 per frame, "
        "after a warm-up; report median, p90 and min milliseconds. Without models, freshly "
        "initialised nets of --preset are timed (speed does not depend on the weights; the JSON "
        "says 'weights': 'random-init'; making them needs the train extra).",
    )
    p.add_argument("--depth-model", help="depth net (.pt/.onnx); default: random-init")
    p.add_argument("--seg-model", help="segmentation net (.pt/.onnx); default: random-init")
    p.add_argument(
        "--preset",
        choices=("tiny", "quick", "paper"),
        default="quick",
        help="size of the random-init nets (default quick)",
    )
    _timing_args(p, frames=200, threads=2, threads_help="ONNX Runtime intra-op threads (2)")
    p.set_defaults(func=_run_perception)


def _run_perception(args) -> int:
    from uivnav.bench.perception import PerceptionBench, bench_perception

    cfg = PerceptionBench(
        depth_model=args.depth_model, seg_model=args.seg_model, preset=args.preset,
        width=args.width, height=args.height, frames=args.frames, warmup=args.warmup,
        threads=args.threads,
    )  # fmt: skip
    return _finish({**bench_perception(cfg), "command": _command(args)}, args)


def _pipeline(targets) -> None:
    p = targets.add_parser(
        "pipeline",
        help="latency of one RGB frame → depth + seg → IR → policy → action",
        description="Time the Navigator on 160×120 frames with ONNX Runtime: pipeline_ms "
        "(median), pipeline_p90_ms, pipeline_hz for the default backbone (top-level keys) and "
        "for every backbone asked for (by_backbone). Uses the shipped models when "
        "src/uivnav/models/manifest.json exists, else random-init nets (same speed; making "
        "random-init nets needs the train extra).",
    )
    p.add_argument(
        "--backbones",
        default="default,resnet50",
        help="comma-separated: default, small_cnn, mobilenet_v3_small, resnet18, resnet50 "
        "(default: default,resnet50)",
    )
    _timing_args(p, frames=200, threads=1, threads_help="ONNX Runtime threads per model (1)")
    p.set_defaults(func=_run_pipeline)


def _run_pipeline(args) -> int:
    from uivnav.bench.pipeline import PipelineBench, bench_pipeline

    cfg = PipelineBench(
        backbones=tuple(b.strip() for b in args.backbones.split(",") if b.strip()),
        frames=args.frames, warmup=args.warmup, threads=args.threads, width=args.width,
        height=args.height,
    )  # fmt: skip
    return _finish({**bench_pipeline(cfg), "command": _command(args)}, args)
