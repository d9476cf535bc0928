"""The ``uivnav`` command: one subcommand per user task, each a thin call into one module.

Each ``_add_*`` function registers one subcommand; its handler builds a typed config from the
arguments and calls a single entry point. Heavy imports happen inside handlers so ``uivnav
--help`` stays fast and the simulator never pulls in torch.
"""

from __future__ import annotations

import argparse
import os
import sys

from uivnav.errors import UivnavError


def _write_json(path: str, obj) -> None:
    """Write a command's JSON result atomically, creating its folder; errors are one line."""
    import json
    from pathlib import Path

    from uivnav.files import write_text

    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_text(out, json.dumps(obj, indent=2, default=str) + "\n")
    except OSError as exc:
        raise UivnavError(f"cannot write {str(out)!r} ({exc.strerror})") from None


def _main_process() -> bool:
    from uivnav.parallel.ddp import is_main_process

    return is_main_process()


def _ray_args(p, what: str) -> None:
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help=f"run each {what} as a Ray task: alone, on a Ray started here; 'auto', HOST:PORT or "
        "ray://HOST:PORT joins a cluster (the ray extra; docs/scale-out.md)",
    )
    p.add_argument("--ray-cpus", type=int, metavar="N", help="CPUs of a local Ray (default: all)")


def _ray_config(args):
    """The RayConfig of ``--ray [ADDRESS] --ray-cpus N`` (None without --ray)."""
    if args.ray is None:
        if args.ray_cpus is not None:
            raise UivnavError("--ray-cpus needs --ray")
        return None
    from uivnav.parallel.tasks import RayConfig

    return RayConfig(args.ray, args.ray_cpus)


def _parse_methods(text: str) -> list[str]:
    return [m.strip() for m in text.split(",") if m.strip()]


# --- sim -------------------------------------------------------------------------------------


def _add_scenarios(sub) -> None:
    p = sub.add_parser("scenarios", help="list the benchmark scenarios (or export one)")
    p.add_argument("--show", metavar="NAME", help="print one scenario's details")
    p.add_argument("--export", metavar="DIR", help="with --show: write it as a site-map file")
    p.set_defaults(func=_cmd_scenarios)


def _cmd_scenarios(args) -> int:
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


def _add_render(sub) -> None:
    p = sub.add_parser(
        "render",
        help="render camera frames (RGB, depth, seg) along a short path, and a top-down map",
        description="Render FRAMES frames one STEP metre apart along the start heading (stopping "
        "short of obstacles and the site edge) into OUT/rgb, OUT/depth (16-bit mm), OUT/seg, "
        "OUT/panel (RGB | depth | seg side by side) and OUT/topdown.png. Example: uivnav render "
        "--scenario rock_reef --out runs/render --water coastal_3C",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--scenario", help="a benchmark scenario (see uivnav scenarios)")
    where.add_argument("--world", help="a site-map YAML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--frames", type=int, default=4, help="frames to render (default 4)")
    p.add_argument("--step", type=float, default=1.0, help="metres between frames (default 1)")
    p.add_argument("--water", default="coastal_1C", help="water type (default coastal_1C)")
    p.add_argument("--seed", type=int, default=0, help="scene detail and sensor-noise seed")
    p.add_argument("--width", type=int, default=160, help="image width in px (default 160)")
    p.add_argument("--height", type=int, default=120, help="image height in px (default 120)")
    p.add_argument(
        "--start",
        metavar="X,Y,HEADING,ALT",
        help="start pose instead of the site's: metres, degrees CCW from east, metres",
    )
    p.add_argument("--no-noise", action="store_true", help="no sensor noise")
    p.set_defaults(func=_cmd_render)


def _cmd_render(args) -> int:
    from pathlib import Path

    from uivnav.sim.camera import CameraConfig
    from uivnav.sim.render import RenderJob, render_job
    from uivnav.sim.scenarios import scenario
    from uivnav.sim.world import StartPose, load_site

    site = scenario(args.scenario) if args.scenario else load_site(args.world)
    if args.start:
        try:
            x, y, heading, alt = (float(v) for v in args.start.split(","))
        except ValueError:
            raise UivnavError(
                f"--start must be X,Y,HEADING,ALT numbers, got {args.start!r}"
            ) from None
        site = site.with_start(StartPose(x, y, heading, alt))
    job = RenderJob(
        site=site, out=Path(args.out), frames=args.frames, water=args.water, seed=args.seed,
        camera=CameraConfig(width=args.width, height=args.height), step_m=args.step,
        noise=not args.no_noise,
    )  # fmt: skip
    paths = render_job(job)
    print(f"wrote {len(paths)} files to {args.out} (panel/, rgb/, depth/, seg/, topdown.png)")
    return 0


def _add_bench(sub) -> None:
    from uivnav.bench.commands import add_bench

    add_bench(sub)


# --- baselines / evaluate --------------------------------------------------------------------


def _add_benchmark(sub) -> None:
    p = sub.add_parser(
        "benchmark",
        help="fly every method on every site and seed; write metrics, summary, report, plots",
    )
    p.add_argument(
        "--scenario",
        action="extend",
        nargs="+",
        metavar="NAME",
        help="benchmark scenario(s) (default: all six unless --world, --generated or --tanks "
        "is given)",
    )
    p.add_argument(
        "--world", action="extend", nargs="+", metavar="FILE", help="site-map YAML file(s)"
    )
    p.add_argument(
        "--generated",
        type=int,
        default=0,
        metavar="N",
        help="add N generated oyster validation sites (never training data; tune on these, "
        "not on the scenarios)",
    )
    p.add_argument(
        "--tanks",
        type=int,
        default=0,
        metavar="N",
        help="add N generated walled test tanks (validation sites, like --generated)",
    )
    p.add_argument("--water", help="water type of every site, e.g. coastal_7C (default coastal_1C)")
    p.add_argument(
        "--sonar",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="mount the simulated forward sonar (Ping2-like) for the safety layer (default: off, "
        "camera only)",
    )
    p.add_argument(
        "--methods",
        type=_parse_methods,
        help="comma-separated, e.g. bcd,bb (default: every available method)",
    )
    p.add_argument("--seeds", type=int, default=5, help="seeds per site and method (default 5)")
    p.add_argument(
        "--budget-m",
        type=float,
        help="distance budget in metres (default: 2 × each site's diagonal)",
    )
    p.add_argument(
        "--current-mps",
        type=float,
        default=0.0,
        help="water current (m/s, a random direction per run, seeded) that dead reckoning does "
        "not see (default 0)",
    )
    p.add_argument(
        "--speed-error",
        type=float,
        default=0.0,
        help="true speed off the nominal by a factor drawn in 1 ± this per run (default 0)",
    )
    p.add_argument(
        "--heading-noise-deg",
        type=float,
        default=0.0,
        help="standard deviation of each period's heading error (deg, default 0)",
    )
    p.add_argument("--out", default="runs/benchmark", help="output folder (replaced when done)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    _ray_args(p, "(site, method, seed) run")
    p.add_argument("--models-dir", help="trained models for the learned methods")
    p.set_defaults(func=_cmd_benchmark)


def _cmd_benchmark(args) -> int:
    from uivnav.evaluate.benchmark import BenchmarkConfig, run_benchmark
    from uivnav.sim.vehicle import DriftConfig, VehicleConfig

    cfg = BenchmarkConfig(
        scenarios=args.scenario, worlds=args.world, generated=args.generated, tanks=args.tanks,
        methods=args.methods, seeds=args.seeds,
        budget_m=args.budget_m, out=args.out, workers=args.workers, models_dir=args.models_dir,
        ray=_ray_config(args), water=args.water, sonar=args.sonar,
        vehicle=VehicleConfig(drift=DriftConfig(args.current_mps, args.speed_error,
                                                args.heading_noise_deg)),
    )  # fmt: skip
    summary = run_benchmark(cfg)
    for method, h in summary["headline"].items():
        ratio = h["ooi_fraction_vs_bcd"]
        print(f"{method:14s} OOI fraction {ratio:.2f}× BCD's" if ratio is not None else method)
    print(f"wrote {args.out}/metrics.csv, summary.json, report.md and plots")
    return 0


# --- perception ------------------------------------------------------------------------------


def _perception_command(args) -> str:
    """The command line of a perception run, rebuilt from the parsed arguments."""
    import shlex

    parts = ["uivnav", args.command] + ([args.target] if getattr(args, "target", None) else [])
    for key, value in vars(args).items():
        if key in ("func", "command", "target") or value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        parts += [flag] if value is True else [flag, str(value)]
    return shlex.join(parts)


def _add_dataset(sub) -> None:
    p = sub.add_parser(
        "dataset",
        help="render a perception dataset from procedurally generated sites",
        description="Render SITES procedural sites × FRAMES frames each (random survey walks at "
        "2–8 m altitude, pitch ±15°, a random water type per site) into OUT in the dataset "
        "format: frames.csv, rgb/, depth/ (16-bit mm), seg/. Rerunning continues an interrupted "
        "run. Benchmark scenarios are never used.",
    )
    p.add_argument("--sites", type=int, default=20, help="procedural sites (default 20)")
    p.add_argument(
        "--tanks",
        type=int,
        default=0,
        help="walled test tanks (12–30 m across, after the sites; default 0)",
    )
    p.add_argument(
        "--frames", type=int, help="frames per site (default 50; --blender: per scene, 12)"
    )
    p.add_argument("--out", required=True, help="dataset folder")
    p.add_argument("--ooi", choices=("oyster", "rock"), default="oyster")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--width", type=int, default=160, help="image width in px (default 160)")
    p.add_argument("--height", type=int, default=120, help="image height in px (default 120)")
    p.add_argument("--site-size", default="40,30", help="site size W,H in metres (default 40,30)")
    _ray_args(p, "site")
    src = p.add_argument_group("other sources (docs/own-footage.md, docs/perception/README.md)")
    one = src.add_mutually_exclusive_group()
    one.add_argument(
        "--blender",
        action="store_true",
        help="validation set rendered by Blender Cycles (needs bpy; never train on it)",
    )
    one.add_argument(
        "--from-video", metavar="FILE", help="frames of your own video (no ground truth)"
    )
    one.add_argument("--from-images", metavar="DIR", help="your own images (PNG/JPEG, RGBA too)")
    src.add_argument("--scenes", type=int, default=8, help="--blender: scenes (default 8)")
    src.add_argument("--samples", type=int, default=16, help="--blender: Cycles samples (16)")
    src.add_argument(
        "--masks",
        metavar="DIR",
        help="--from-images: OOI mask PNGs named like the images (0/1/2 or 0/255)",
    )
    src.add_argument("--every", type=int, default=1, help="--from-video: keep every n-th frame")
    src.add_argument("--max-frames", type=int, help="--from-video/--from-images: at most this many")
    src.add_argument(
        "--resize",
        choices=("crop", "refuse"),
        default="crop",
        help="frames of another size: centre crop to 4:3 and resize, or refuse",
    )
    p.set_defaults(func=_run_dataset)


def _run_dataset(args) -> int:
    from uivnav.perception.dataset import DatasetConfig, make_dataset

    if args.blender or args.from_video or args.from_images:
        return _run_dataset_source(args)
    try:
        w, h = (float(v) for v in args.site_size.split(","))
    except ValueError:
        raise UivnavError(f"--site-size must be W,H in metres, got {args.site_size!r}") from None
    cfg = DatasetConfig(
        out=args.out, sites=args.sites, tanks=args.tanks, frames=args.frames or 50, ooi=args.ooi,
        seed=args.seed, width=args.width, height=args.height, site_size_m=(w, h),
        ray=_ray_config(args),
    )  # fmt: skip
    print(f"wrote {make_dataset(cfg)}")
    return 0


def _run_dataset_source(args) -> int:
    """``uivnav dataset --blender`` / ``--from-video`` / ``--from-images``."""
    if args.blender:
        from uivnav.perception.blender import BlenderConfig, render_blender

        cfg = BlenderConfig(
            out=args.out, scenes=args.scenes, frames=args.frames or 12, seed=args.seed,
            width=args.width, height=args.height, samples=args.samples,
        )  # fmt: skip
        out = render_blender(cfg)
        print(f"wrote {out} ({cfg.scenes * cfg.frames} Blender frames: validation only)")
        return 0
    from uivnav.perception.footage import FootageConfig, import_footage

    cfg = FootageConfig(
        source=args.from_video or args.from_images, out=args.out,
        kind="video" if args.from_video else "images", masks=args.masks, every=args.every,
        max_frames=args.max_frames, width=args.width, height=args.height, resize=args.resize,
        ooi=args.ooi,
    )  # fmt: skip
    out, n = import_footage(cfg)
    print(f"wrote {out} ({n} frames, {cfg.width}×{cfg.height} px, no ground truth)")
    return 0


def _perception_train_parser(sub, task: str) -> None:
    what = "monocular depth (berHu loss)" if task == "depth" else "OOI segmentation (Jaccard loss)"
    p = sub.add_parser(
        f"train-{task}",
        help=f"train the {what} U-Net on a dataset folder",
        description=f"Train the {what} U-Net with Adam and lr decay on DATA, holding out whole "
        f"sites for validation. Writes OUT/{task}.pt every epoch (plus {task}_last.pt for "
        f"resuming: rerun the same command after a crash), then {task}.onnx and "
        f"{task}_metrics.json, and prints the validation report.",
    )
    p.add_argument("--data", required=True, help="dataset folder (uivnav dataset)")
    p.add_argument("--out", default="runs/perception", help="output folder")
    p.add_argument("--preset", choices=("tiny", "quick", "paper"), default="quick",
                   help="net size: tiny (tests), quick (2 CPU cores), paper (GPU)")  # fmt: skip
    p.add_argument("--widths", help="override the preset's channel widths, e.g. 16,32,64,128")
    p.add_argument("--stem-stride", type=int, choices=(1, 2, 4), help="override the preset's")
    p.add_argument("--epochs", type=int, help="default: the preset's (tiny 2, quick 15, paper 100)")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--lr-decay", choices=("cosine", "step", "none"), default="cosine")
    p.add_argument("--val-fraction", type=float, default=0.2, help="share of sites held out")
    p.add_argument("--ooi", choices=("oyster", "rock"), help="use only frames of this OOI kind")
    p.add_argument("--max-frames", type=int, help="use at most this many frames")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast (faster on CPU)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--restart", action="store_true", help="ignore OUT's last checkpoint")
    p.add_argument("--init", metavar="MODEL",
                   help="fine-tune from our .pt/.onnx net, e.g. src/uivnav/models/seg_oyster.onnx "
                   "(its architecture; BatchNorm statistics frozen)")  # fmt: skip
    p.add_argument("--augment", action="store_true",
                   help="photometric camera-response augmentation (white balance, exposure, "
                   "gamma, vignetting, blur, noise; perception/augment.py)")  # fmt: skip
    p.set_defaults(func=lambda args: _run_train_perception(args, task))


def _add_train_depth(sub) -> None:
    _perception_train_parser(sub, "depth")


def _add_train_seg(sub) -> None:
    _perception_train_parser(sub, "seg")


def _run_train_perception(args, task: str) -> int:
    from uivnav.perception.train import TrainConfig, train

    try:
        widths = tuple(int(w) for w in args.widths.split(",")) if args.widths else None
    except ValueError:
        raise UivnavError(f"--widths must be integers like 16,32,64, got {args.widths!r}") from None
    cfg = TrainConfig(
        task=task, data=args.data, out=args.out, preset=args.preset, widths=widths,
        stem_stride=args.stem_stride, epochs=args.epochs,
        batch_size=args.batch_size, lr=args.lr, lr_decay=args.lr_decay,
        val_fraction=args.val_fraction, ooi=args.ooi, max_frames=args.max_frames, seed=args.seed,
        bf16=args.bf16, device=args.device, threads=args.threads, restart=args.restart,
        init=args.init, augment=args.augment,
        command=_perception_command(args),
    )  # fmt: skip
    result = train(cfg)
    if _main_process():  # under torchrun, rank 0 reports
        print(result.report())
    return 0


def _perception_source_args(p, required: bool = False) -> None:
    p.add_argument("--depth-model", required=required, help="depth net: our .pt/.onnx or yours")
    p.add_argument("--seg-model", required=required, help="segmentation net: .pt/.onnx")
    p.add_argument("--depth-mode", choices=("metric", "relative", "inverse"), default="metric",
                   help="how to read a foreign depth model's output (default metric)")  # fmt: skip
    p.add_argument("--depth-scale", type=float, help="metres per unit for relative/inverse depth")
    p.add_argument("--ooi-channel", type=int, default=0, help="OOI channel of a C>1 seg model")
    p.add_argument("--threads", type=int, default=2, help="ONNX Runtime intra-op threads")


def _perception_source(args):
    from uivnav.perception.infer import DepthSpec, Perception, SegSpec

    if args.depth_model is None and args.seg_model is None:
        return None
    if args.depth_model is None or args.seg_model is None:
        raise UivnavError("give both --depth-model and --seg-model")
    return Perception.load(
        args.depth_model, args.seg_model, threads=args.threads,
        depth_spec=DepthSpec(args.depth_mode, args.depth_scale),
        seg_spec=SegSpec(args.ooi_channel),
    )  # fmt: skip


def _add_ir(sub) -> None:
    p = sub.add_parser(
        "ir",
        help="write the SegDepth IR (Algorithm 1) of every frame of a dataset",
        description="Write DATASET/SUBDIR/ (default ir/) with the IR of each frame, from the "
        "ground-truth depth and seg, or from the frames' RGB through --depth-model/--seg-model.",
    )
    p.add_argument("--dataset", required=True, help="dataset folder")
    p.add_argument("--subdir", default="ir", help="output folder inside the dataset (default ir)")
    p.add_argument("--max-depth", type=float, help="depth scale in m (default: the source's)")
    p.add_argument("--cmap", help="OOI colormap (default: the source's, else plasma)")
    _perception_source_args(p)
    p.set_defaults(func=_run_ir)


def _run_ir(args) -> int:
    from uivnav.perception.dataset import write_ir

    out = write_ir(args.dataset, _perception_source(args), args.subdir, args.max_depth, args.cmap)
    print(f"wrote {out}")
    return 0


def _add_perception_eval(sub) -> None:
    p = sub.add_parser(
        "perception-eval",
        help="depth and OOI metrics of perception models on a dataset (ONNX Runtime path)",
        description="Run the models as the vehicle does (ONNX Runtime) on every frame of DATA and "
        "print depth AbsRel / RMSE / δ<1.25, OOI IoU / F1 within the usable range (and IoU "
        "over all pixels) and obstacle-pixel depth: AbsRel, δ<1.25 and the share predicted "
        "farther than 1.25× the truth. Use a dataset made with another --seed for held-out "
        "sites; a folder without depth/ (own footage with masks) gets OOI figures only.",
    )
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--usable-range", type=float, default=10.0, help="metres (default 10)")
    p.add_argument("--json", help="also write the metrics as JSON")
    _perception_source_args(p, required=True)
    p.set_defaults(func=_run_perception_eval)


def _run_perception_eval(args) -> int:

    from uivnav.perception.infer import evaluate_perception

    res = evaluate_perception(_perception_source(args), args.data, args.usable_range)
    res["command"] = _perception_command(args)
    d, s, o = res["depth"], res["seg"], res["obstacles"]
    head = f"{res['frames']} frames from {res['sites']} sites"
    if d is None:  # own footage with masks: no depth to score
        print(f"{head}; no depth: OOI IoU {s['iou']:.3f}, F1 {s['f1']:.3f} (all pixels)")
    else:
        print(
            f"{head}; within {args.usable_range:g} m: depth AbsRel {d['abs_rel']:.3f}, RMSE "
            f"{d['rmse_m']:.3f} m, δ<1.25 {d['delta1']:.3f}; OOI IoU {s['iou']:.3f}, F1 "
            f"{s['f1']:.3f} (all pixels: IoU {s['iou_all']:.3f}); obstacle pixels "
            f"({o['pixels']}): AbsRel {o['abs_rel']:.3f}, δ<1.25 {o['delta1']:.3f}, predicted "
            f"too far (>1.25×) {o['too_far']:.3f}"
        )
    if args.json:
        _write_json(args.json, res)
    return 0


def _add_perception_panel(sub) -> None:
    p = sub.add_parser(
        "perception-panel",
        help="picture of each perception stage for a few frames (RGB, depth, mask, IR, GT IR)",
    )
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--out", default="docs/perception/stages.png")
    p.add_argument("--frames", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    _perception_source_args(p, required=True)
    p.set_defaults(func=_run_perception_panel)


def _run_perception_panel(args) -> int:
    from uivnav.perception.infer import stages_panel

    perception = _perception_source(args)
    print(f"wrote {stages_panel(perception, args.data, args.out, args.frames, args.seed)}")
    return 0


# --- label -----------------------------------------------------------------------------------


def _add_label(sub) -> None:
    p = sub.add_parser(
        "label",
        help="label IR frames of a dataset in the browser (yaw and pitch classes)",
        description="Serve the labelling GUI for DATASET_DIR on HOST:PORT. Labels are appended to "
        "DATASET_DIR/labels.csv at once; restarting resumes at your first unlabelled frame.",
    )
    p.add_argument("dataset", metavar="DATASET_DIR")
    p.add_argument("--annotator", help="your name in labels.csv (default: your login name)")
    p.add_argument("--port", type=int, help="port (default 8765; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--prefetch", type=int, default=8, help="frames the page loads ahead")
    p.add_argument(
        "--screenshot",
        metavar="PNG",
        help="save a picture of the GUI as headless Chromium shows it, then exit",
    )
    p.set_defaults(func=_run_label)


def _run_label(args) -> int:
    from pathlib import Path

    from uivnav.label.server import LabelServerConfig, screenshot, serve

    kwargs = {"annotator": args.annotator} if args.annotator else {}
    port = args.port if args.port is not None else (0 if args.screenshot else 8765)
    config = LabelServerConfig(
        Path(args.dataset), host=args.host, port=port, prefetch=args.prefetch, **kwargs
    )
    if args.screenshot:
        print(f"wrote {screenshot(config, Path(args.screenshot))}")
        return 0
    serve(config)
    return 0


def _add_labels(sub) -> None:
    p = sub.add_parser("labels", help="inspect a dataset's labels.csv")
    labels_sub = p.add_subparsers(dest="labels_command", required=True, metavar="COMMAND")
    s = labels_sub.add_parser(
        "stats",
        help="labels per annotator, unreadable lines, agreement between annotators",
        description="Counts and class histograms per annotator, the lines of labels.csv that "
        "could not be read, and for each pair of annotators the share of frames where they agree "
        "exactly and within ±1 class per axis, with Cohen's kappa.",
    )
    s.add_argument("dataset", metavar="DATASET_DIR")
    s.add_argument("--annotators", help="comma-separated names to compare (default: all)")
    s.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    s.set_defaults(func=_run_labels_stats)


def _add_autolabel(sub) -> None:
    p = sub.add_parser(
        "autolabel",
        help="label every frame of a dataset with the programmed expert (source expert)",
        description="Append an expert label (annotator 'expert') to DATASET_DIR/labels.csv for "
        "every frame it has not labelled yet, judged from the frame's ground-truth depth and "
        "segmentation; an interrupted run continues where it stopped.",
    )
    p.add_argument("dataset", metavar="DATASET_DIR")
    p.add_argument(
        "--target-altitude", type=float, default=5.0, help="survey altitude in metres (default 5)"
    )
    p.add_argument(
        "--search",
        choices=["straight", "left", "right"],
        help="what to do with no OOI in view (default: the expert's default)",
    )
    p.add_argument(
        "--no-attitude",
        action="store_true",
        help="ignore frames.csv pitch_deg and estimate the pitch from the seabed",
    )
    p.set_defaults(func=_run_autolabel)


def _run_autolabel(args) -> int:
    from dataclasses import replace

    from uivnav.label.expert import AutolabelConfig, ExpertConfig, autolabel

    expert = ExpertConfig(target_altitude_m=args.target_altitude)
    if args.search:
        expert = replace(expert, search=args.search)
    cfg = AutolabelConfig(args.dataset, expert=expert, use_attitude=not args.no_attitude)
    result = autolabel(cfg)
    for problem in result["problems"][:20]:
        print(f"  skipped: {problem}")
    print(
        f"labelled {result['labelled']} frames ({result['already']} already had an expert "
        f"label, {len(result['problems'])} problem(s)) in {result['labels_file']}"
    )
    return 0


def _run_labels_stats(args) -> int:
    from pathlib import Path

    from uivnav.label.labels import format_stats, labels_stats

    names = _parse_methods(args.annotators) if args.annotators else None
    stats = labels_stats(Path(args.dataset), names)
    print(format_stats(stats))
    if args.json:
        _write_json(args.json, stats)
    return 0


# --- policy ----------------------------------------------------------------------------------


def _policy_command(args, positional: tuple[str, ...] = ()) -> str:
    """The command line that reproduces a run, rebuilt from the parsed arguments."""
    import shlex

    parts = ["uivnav", args.command] + [str(getattr(args, k)) for k in positional]
    for key, value in vars(args).items():
        if key in ("func", "command", *positional) or value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        parts += [flag] if value is True else [flag, str(value)]
    return shlex.join(parts)


def _policy_train_args(p, epochs_help: str) -> None:
    p.add_argument(
        "--backbone",
        help="small_cnn | mobilenet_v3_small | resnet18 | resnet50 (default: the profile's)",
    )
    p.add_argument(
        "--profile",
        choices=("tiny", "quick", "paper"),
        default="quick",
        help="tiny (tests), quick (small backbone, 2 CPU cores), paper (ResNet-50)",
    )
    p.add_argument("--epochs", type=int, help=epochs_help)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 1e-3)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast")
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--seed", type=int, default=0)


def _add_train_policy(sub) -> None:
    p = sub.add_parser(
        "train-policy",
        help="train the navigation policy on labelled IR frames (behaviour cloning)",
        description="Train the two-head (yaw, pitch) policy on DATASET_DIR's labels in force "
        "with the paper's loss (λ·CCE + (1−λ)·KL on Gaussian-smoothed targets). Writes OUT/"
        "policy.pt (best epoch), policy.onnx, per-epoch checkpoints (for --resume), history.csv, "
        "metrics.json and confusion_{yaw,pitch}.png.",
    )
    p.add_argument("dataset", metavar="DATASET_DIR")
    p.add_argument("--out", default="runs/policy", help="output folder (default runs/policy)")
    _policy_train_args(p, "default: the profile's (tiny 2, quick 15, paper 100)")
    p.add_argument("--val-fraction", type=float, default=0.25, help="held-out share (whole worlds)")
    p.add_argument(
        "--flip",
        action="store_true",
        help="mirrored-frame augmentation (only for mirror-symmetric labels; the expert's "
        "search turn is one-sided)",
    )
    p.add_argument("--resume", action="store_true", help="continue from OUT's last epoch")
    p.add_argument("--init", metavar="CKPT", help="fine-tune from this policy checkpoint")
    p.add_argument("--annotator", help="train on this annotator's labels only")
    p.add_argument("--lam", type=float, default=0.1, help="weight of the hard-target CCE")
    p.add_argument("--sigma", type=float, default=0.6, help="label smoothing width (classes)")
    p.add_argument("--cmap", help="IR colormap (default plasma)")
    p.add_argument("--max-depth", type=float, help="IR depth scale in m (default 20)")
    p.set_defaults(func=_run_train_policy)


def _run_train_policy(args) -> int:
    from uivnav.policy.loss import LossConfig
    from uivnav.policy.model import IRSpec
    from uivnav.policy.train import TrainConfig, train_policy

    pairs = (("cmap", args.cmap), ("max_depth_m", args.max_depth))
    ir = IRSpec(**{k: v for k, v in pairs if v is not None})
    cfg = TrainConfig(
        dataset=args.dataset, out=args.out, profile=args.profile, backbone=args.backbone,
        epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, device=args.device,
        seed=args.seed, val_fraction=args.val_fraction, flip=args.flip, bf16=args.bf16,
        resume=args.resume, init=args.init, annotator=args.annotator,
        loss=LossConfig(args.lam, args.sigma), ir=ir, threads=args.threads,
        command=_policy_command(args, ("dataset",)),
    )  # fmt: skip
    res = train_policy(cfg)
    if not _main_process():  # under torchrun, rank 0 reports
        return 0
    m = res.metrics
    print(
        f"best epoch {m['epoch']}: yaw exact {m['yaw_exact']:.3f} / ±1 {m['yaw_within1']:.3f}, "
        f"pitch exact {m['pitch_exact']:.3f} / ±1 {m['pitch_within1']:.3f}"
    )
    print(f"wrote {res.policy_path} and {res.onnx_path}")
    return 0


def _add_dagger(sub) -> None:
    p = sub.add_parser(
        "dagger",
        help="DAgger: fly the policy, have the expert label what it saw, retrain, N rounds",
        description="Each round evaluates the current policy in closed loop on fixed held-out "
        "generated sites, then flies it on new generated sites, appends the visited frames with "
        "expert labels to DATASET and fine-tunes on the aggregate. Writes OUT/dagger.csv and "
        "OUT/dagger.json (OOI fraction and collisions per round).",
    )
    p.add_argument("--dataset", required=True, metavar="DIR", help="dataset folder (appended to)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", default="runs/dagger", help="output folder (default runs/dagger)")
    p.add_argument("--policy", metavar="CKPT", help="start policy .pt (default: train BC first)")
    p.add_argument("--sites", type=int, help="collection sites per round (profile default)")
    p.add_argument(
        "--tanks", type=int, default=0, help="walled tanks flown per round besides the sites"
    )
    p.add_argument("--eval-sites", type=int, help="held-out evaluation sites (profile default)")
    p.add_argument("--steps", type=int, help="control steps per flight (profile default)")
    p.add_argument(
        "--controller",
        choices=("gt-ir", "nets"),
        default="gt-ir",
        help="gt-ir: ground-truth IR (fast); nets: the perception nets (UIVNav)",
    )
    p.add_argument("--depth-model", help="with --controller nets (default: shipped models)")
    p.add_argument("--seg-model", help="with --controller nets (default: shipped models)")
    p.add_argument("--ooi", choices=("oyster", "rock"), default="oyster")
    _policy_train_args(p, "fine-tuning epochs per round (profile default)")
    _ray_args(p, "flight")
    p.set_defaults(func=_run_dagger)


def _run_dagger(args) -> int:
    from uivnav.policy.dagger import DaggerConfig, format_table, run_dagger

    train = {"batch_size": args.batch_size, "lr": args.lr, "device": args.device,
             "bf16": args.bf16, "threads": args.threads, "backbone": args.backbone,
             "seed": args.seed}  # fmt: skip
    cfg = DaggerConfig(
        dataset=args.dataset, out=args.out, rounds=args.rounds, profile=args.profile,
        policy=args.policy, sites=args.sites, tanks=args.tanks, eval_sites=args.eval_sites,
        steps=args.steps, epochs=args.epochs, controller=args.controller,
        depth_model=args.depth_model, seg_model=args.seg_model, ooi=args.ooi, seed=args.seed,
        train=train, command=_policy_command(args), ray=_ray_config(args),
    )  # fmt: skip
    res = run_dagger(cfg)
    print(format_table(res.rows))
    print(f"wrote {args.out}/dagger.csv, {args.out}/dagger.json; final policy {res.policy_path}")
    return 0


# --- reproduce -------------------------------------------------------------------------------


def _add_survey(sub) -> None:
    p = sub.add_parser(
        "survey",
        help="fly one controller over a site: trajectory map, metrics, optional video",
        description="Fly CONTROLLER (a benchmark method: uivnav, uivnav-gt-ir, expert, bcd, bb, "
        "random) over a scenario or a site-map file and write OUT/trajectory.png and "
        "OUT/metrics.json; with --video FILE (.gif or .mp4) also an animation of the camera "
        "frame, the IR and the map with the trajectory so far.",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scenario", default=None, help="a benchmark scenario (default e_shape)")
    where.add_argument("--world", help="a site-map YAML file")
    p.add_argument("--controller", default="random")
    p.add_argument("--out", default="runs/survey")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budget-m", type=float, default=None, help="distance budget (m)")
    p.add_argument("--video", default=None, help="write an animation (.gif or .mp4)")
    p.add_argument("--fps", type=int, default=8)
    p.add_argument("--models-dir", default=None, help="models folder (default: shipped)")
    p.set_defaults(func=_cmd_survey)


def _cmd_survey(args) -> int:
    from uivnav.evaluate.survey import SurveyConfig, survey

    m = survey(SurveyConfig(
        scenario=None if args.world else (args.scenario or "e_shape"), world=args.world,
        controller=args.controller, out=args.out, seed=args.seed, budget_m=args.budget_m,
        video=args.video, fps=args.fps, models_dir=args.models_dir,
    ))  # fmt: skip
    budget = f" of a {m['budget_m']:.0f} m budget" if m["budget_m"] else ""
    fraction, imaged = m["ooi_fraction"], m["ooi_imaged_share"]
    print(
        f"{m['controller']} on {m['site']}: {m['path_length_m']:.1f} m flown{budget}, "
        f"{m['ooi_distance_m']:.1f} m over OOI (OOI fraction "
        f"{'–' if fraction is None else f'{100 * fraction:.1f}%'}), OOI imaged "
        f"{'–' if imaged is None else f'{100 * imaged:.1f}%'}, collisions {m['collisions']}, "
        f"ended by {m['termination']}; wrote {args.out}/trajectory.png, metrics.json"
        + (f", {args.video}" if args.video else "")
    )
    return 0


def _add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="the whole paper pipeline, stage by stage (resumable), then the benchmark",
        description="Datasets → depth and segmentation nets → IR → expert labels → behaviour "
        "cloning → DAgger → models → benchmark, each stage skipped when its outputs match its "
        "inputs. quick fits 2 CPU cores; paper uses the paper's sizes (ResNet-50; use a GPU).",
    )
    p.add_argument("--profile", default="quick", help="tiny | quick | paper")
    p.add_argument("--out", default="runs/reproduce")
    p.add_argument("--device", default="cpu", help="cpu | cuda")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None, help="torch threads for training")
    p.add_argument("--ship", action="store_true", help="copy the models into the package")
    p.add_argument(
        "--tanks",
        action="store_true",
        help="also train the policy in walled test tanks (the profile's policy_tanks and "
        "dagger_tanks); an experiment, not the shipped recipe (see the README)",
    )
    _ray_args(p, "dataset site, DAgger flight and benchmark run")
    p.set_defaults(func=_cmd_reproduce)


def _cmd_reproduce(args) -> int:
    from uivnav.evaluate.reproduce import ReproduceConfig, reproduce

    result = reproduce(ReproduceConfig(
        out=args.out, profile=args.profile, device=args.device, seed=args.seed, ship=args.ship,
        threads=args.threads, tanks=args.tanks, ray=_ray_config(args),
    ))  # fmt: skip
    print(f"wrote {result['report']}")
    return 0


# --- deploy ----------------------------------------------------------------------------------


def _deploy_pwm_args(p) -> None:
    g = p.add_argument_group("PWM law (PWM = 1500 µs + k·c·α per DOF, clamped to 1100–1900)")
    g.add_argument("--alpha", type=float, default=1.0, help="ν = c·α (default 1)")
    for dof in ("pitch", "yaw", "surge", "heave"):
        g.add_argument(f"--gain-{dof}", type=float, default=100.0, help="µs per unit ν")
    g.add_argument("--surge-command", type=float, default=1.0, help="constant forward c")
    g.add_argument("--pwm-min", type=int, default=1100)
    g.add_argument("--pwm-max", type=int, default=1900)


def _deploy_pwm_config(args):
    from uivnav.deploy.pwm import PwmConfig

    return PwmConfig(
        alpha=args.alpha,
        gain_pitch=args.gain_pitch,
        gain_yaw=args.gain_yaw,
        gain_surge=args.gain_surge,
        gain_heave=args.gain_heave,
        surge_command=args.surge_command,
        pwm_min=args.pwm_min,
        pwm_max=args.pwm_max,
    )


def _deploy_loop_args(p) -> None:
    p.add_argument("--rate", type=float, default=0.5, help="control rate in Hz (paper: 0.5)")
    p.add_argument("--timeout", type=float, default=0.5, help="stale-frame failsafe, s")
    p.add_argument("--heartbeat-timeout", type=float, default=3.0, help="lost-link failsafe, s")
    p.add_argument("--grace", type=float, default=3.0, help="neutral → disarm delay, s")
    p.add_argument("--resize", action="store_true", help="centre-crop + resize other sizes")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--max-ticks", type=int, default=None, help="stop after N control ticks")
    p.add_argument(
        "--navigator",
        choices=("default", "hold"),
        default="default",
        help="default: the shipped Navigator; hold: constant straight-and-level, for testing "
        "the link only (it does not navigate)",
    )


def _deploy_loop_config(args, mode):
    from uivnav.deploy.loop import LoopConfig

    return LoopConfig(
        rate_hz=args.rate,
        frame_timeout_s=args.timeout,
        heartbeat_timeout_s=args.heartbeat_timeout,
        grace_s=args.grace,
        resize=args.resize,
        mode=mode,
        dry_run=getattr(args, "dry_run", False),
        max_ticks=args.max_ticks,
        duration_s=args.duration,
        pwm=_deploy_pwm_config(args),
    )


def _deploy_exit(summary) -> int:
    print(
        f"deploy: {summary.reason} after {summary.ticks} ticks, {summary.commands} commands, "
        f"{len(summary.failsafes)} failsafe(s) in {summary.duration_s:.1f} s",
        file=sys.stderr,
    )
    if summary.ok:
        return 0
    return 130 if summary.reason == "interrupted" else 1


def _add_deploy(sub) -> None:
    p = sub.add_parser(
        "deploy",
        help="fly the Navigator on a vehicle (MAVLink/ArduSub or dry run) with failsafes",
        description="Camera frames → Navigator → PWM law → vehicle at a fixed rate. Failsafes: "
        "stale frame, lost heartbeat, navigator error or Ctrl-C → neutral PWM at once, disarm "
        "after --grace. Example: uivnav deploy --source sim:127.0.0.1:8090 "
        "--vehicle mavlink:udpin:127.0.0.1:14550 --record run.mcap",
    )
    p.add_argument(
        "--source",
        required=True,
        help="sim:HOST:PORT | folder:DIR | blueos[:PORT] | ros2:/topic | device index | "
        "video file | stream URL",
    )
    p.add_argument(
        "--vehicle",
        default="dry-run",
        help="mavlink:CONNECTION (BlueOS: mavlink:udpin:0.0.0.0:14550; serial: "
        "mavlink:/dev/ttyACM0[,BAUD]) or dry-run",
    )
    p.add_argument("--dry-run", action="store_true", help="connect, but never arm or send")
    p.add_argument("--mode", default="ALT_HOLD", help="ArduSub mode set before arming")
    p.add_argument("--record", default=None, help="MCAP recording of IR, actions, PWM")
    p.add_argument("--no-camera-record", action="store_true", help="record IR only, no RGB")
    p.add_argument("--connect-timeout", type=float, default=10.0, help="heartbeat wait, s")
    p.add_argument(
        "--sonar",
        metavar="SPEC",
        help="forward Ping/Ping2 sonar for the safety layer: udp:HOST:PORT or "
        "serial:DEVICE[:BAUD] (default: none, camera only)",
    )
    _deploy_loop_args(p)
    _deploy_pwm_args(p)
    p.set_defaults(func=_run_deploy)


def _run_deploy(args) -> int:
    from uivnav.deploy.loop import DeployConfig, deploy

    cfg = DeployConfig(
        source=args.source,
        vehicle=args.vehicle,
        navigator=args.navigator,
        record=args.record,
        record_camera=not args.no_camera_record,
        connect_timeout_s=args.connect_timeout,
        loop=_deploy_loop_config(args, args.mode),
        sonar=args.sonar,
    )
    return _deploy_exit(deploy(cfg))


def _add_ros2(sub) -> None:
    p = sub.add_parser(
        "ros2",
        help="ROS 2 node: sensor_msgs/Image in, action / cmd_vel / IR / status out",
        description="Node 'uivnav' (needs the ros2 extra). Publishes /uivnav/action, "
        "/uivnav/cmd_vel, /uivnav/ir, /uivnav/status. Example: uivnav ros2 --image-topic "
        "/camera/image_raw -- --ros-args -p rate_hz:=0.5",
    )
    p.add_argument("--image-topic", default="/camera/image_raw")
    _deploy_loop_args(p)
    _deploy_pwm_args(p)
    p.add_argument(
        "--sonar",
        metavar="SPEC",
        help="forward Ping/Ping2 sonar for the safety layer: udp:HOST:PORT or "
        "serial:DEVICE[:BAUD] (default: none, camera only)",
    )
    p.add_argument("ros_args", nargs="*", help="arguments for rclpy after --, e.g. --ros-args")
    p.set_defaults(func=_run_ros2)


def _run_ros2(args) -> int:
    from uivnav.deploy.loop import make_navigator
    from uivnav.deploy.ros2_node import Ros2Config, run_ros2

    cfg = Ros2Config(
        image_topic=args.image_topic,
        loop=_deploy_loop_config(args, None),
        ros_args=tuple(args.ros_args),
        sonar=args.sonar,
    )
    return _deploy_exit(run_ros2(cfg, make_navigator(args.navigator, cfg.loop.period_s)))


def _add_sim_vehicle(sub) -> None:
    p = sub.add_parser(
        "sim-vehicle",
        help="a simulated BlueROV2 speaking ArduSub MAVLink, serving camera frames",
        description="Emulates ArduSub over MAVLink (heartbeat, modes, arming, RC override, its "
        "usual telemetry at its usual rates, a small parameter set) and moves the simulated "
        "vehicle; frames on http://127.0.0.1:PORT/frame. A ground station such as MAVProxy or "
        "QGC can connect. Example: uivnav "
        "sim-vehicle --site grid_world --connection udpout:127.0.0.1:14550 --frame-port 8090",
    )
    p.add_argument("--site", default="grid_world", help="scenario name or site YAML file")
    p.add_argument("--connection", default="udpout:127.0.0.1:14550", help="MAVLink endpoint")
    p.add_argument("--frame-port", type=int, default=8090, help="HTTP camera port (0: any)")
    p.add_argument("--time-scale", type=float, default=1.0, help="sim seconds per wall second")
    p.add_argument("--camera-fps", type=float, default=5.0)
    p.add_argument("--water", default="coastal_1C", help="water type preset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, help="stop after S wall seconds")
    p.add_argument("--trajectory", default=None, help="write trajectory + metrics JSON here")
    p.add_argument(
        "--sonar",
        metavar="udpin:HOST:PORT",
        help="serve the simulated forward sonar over the Ping protocol here "
        "(deploy --sonar udp:HOST:PORT reads it)",
    )
    _deploy_pwm_args(p)
    p.set_defaults(func=_run_sim_vehicle)


def _run_sim_vehicle(args) -> int:
    import json

    from uivnav.deploy.sim_vehicle import SimServeConfig, SimVehicleConfig, serve

    sim = SimVehicleConfig(
        connection=args.connection,
        frame_port=args.frame_port,
        time_scale=args.time_scale,
        camera_fps=args.camera_fps,
        water=args.water,
        seed=args.seed,
        pwm=_deploy_pwm_config(args),
        sonar=args.sonar,
    )
    cfg = SimServeConfig(
        site=args.site, sim=sim, duration_s=args.duration, trajectory=args.trajectory
    )
    print(json.dumps(serve(cfg), indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uivnav", description="Underwater information-driven vision-based navigation."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, value in sorted(globals().items()):
        if name.startswith("_add_") and callable(value):
            value(sub)
    return parser


# packages a plain install leaves out, and the extra that brings each (pyproject.toml)
EXTRAS = {"torch": "train", "torchvision": "train", "onnxscript": "train"}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
    except UivnavError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        extra = EXTRAS.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        print(
            f"error: `uivnav {args.command}` needs {exc.name}, which is not installed: "
            f"pip install 'uivnav[{extra}]' (in a clone: pip install -e '.[{extra}]')",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader (`| head`) left: send what is still buffered nowhere (Python's recipe)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
