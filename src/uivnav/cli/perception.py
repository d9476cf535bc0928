"""Perception commands: ``dataset`` (and its other sources), ``train-depth``, ``train-seg``,
``ir``, ``perception-eval`` and ``perception-panel``."""

from __future__ import annotations

from dataclasses import dataclass, field

from uivnav.cli.options import Command, Opt, csv, csv_or_none, write_json
from uivnav.errors import UivnavError, require_seed

# --- dataset ---------------------------------------------------------------------------------


def _dataset_config():
    from uivnav.perception.dataset import DatasetConfig

    return DatasetConfig


def _dataset_options():
    from uivnav.perception.dataset import DatasetConfig

    return {DatasetConfig: {"site_size_m": Opt(name="site-size", type=csv(float, "W,H"))}}


def _frame_count(root) -> int:
    from pathlib import Path

    from uivnav.io.frames import FRAMES_CSV, read_frames

    return len(read_frames(root)) if (Path(root) / FRAMES_CSV).is_file() else 0


def _dataset(cfg) -> int:
    from uivnav.perception.dataset import make_dataset

    before = _frame_count(cfg.out)
    root = make_dataset(cfg)
    total = _frame_count(root)
    if total == before:
        print(f"{root} already holds these {total} frames: nothing rendered")
    else:
        print(f"wrote {root} ({total - before} frames rendered, {total} in all)")
    return 0


def _blender_config():
    from uivnav.perception.blender import BlenderConfig

    return BlenderConfig


def _blender(cfg) -> int:
    from uivnav.perception.blender import render_blender

    out = render_blender(cfg)
    print(f"wrote {out} ({cfg.scenes * cfg.frames} Blender frames: validation only)")
    return 0


def _footage_config():
    from uivnav.perception.footage import FootageConfig

    return FootageConfig


def _footage_options(kind: str):
    def options():
        from uivnav.perception.footage import FootageConfig

        what = "your own video file" if kind == "video" else "a folder of your own images"
        return {FootageConfig: {"source": Opt(name=f"from-{kind}", help=what)}}

    return options


def _footage(cfg) -> int:
    from uivnav.perception.footage import import_footage

    out, n = import_footage(cfg)
    print(f"wrote {out} ({n} frames, {cfg.width}×{cfg.height} px, no ground truth)")
    return 0


_SOURCES = "(docs/own-footage.md, docs/perception/README.md)"
DATASET_VARIANTS = (
    Command(
        "dataset --blender",
        "a validation set rendered by Blender Cycles (needs bpy; never train on it)",
        _blender_config,
        _blender,
        description="Render SCENES scenes × FRAMES frames with Blender Cycles into OUT in the "
        f"dataset format: a validation set, never training data {_SOURCES}.",
        drop="--blender",
    ),
    Command(
        "dataset --from-video",
        "frames of your own video (no ground truth)",
        _footage_config,
        _footage,
        description=f"Import every EVERY-th frame of a video into OUT {_SOURCES}.",
        options=_footage_options("video"),
        fixed={"kind": "video"},
    ),
    Command(
        "dataset --from-images",
        "your own images (PNG/JPEG, RGBA too), optionally with OOI masks",
        _footage_config,
        _footage,
        description=f"Import a folder of images (and --masks, OOI mask PNGs named like the "
        f"images: 0/1/2 or 0/255) into OUT {_SOURCES}.",
        options=_footage_options("images"),
        fixed={"kind": "images"},
    ),
)

DATASET = Command(
    "dataset",
    "render a perception dataset from procedurally generated sites",
    _dataset_config,
    _dataset,
    description="Render SITES procedural sites × FRAMES frames each (random survey walks at "
    "2–8 m altitude, pitch ±15°, a random water type per site) into OUT in the dataset "
    "format: frames.csv, rgb/, depth/ (16-bit mm), seg/. Rerunning continues an interrupted "
    "run. Benchmark scenarios are never used. Other sources: `uivnav dataset --blender`, "
    "`--from-video FILE`, `--from-images DIR` (each with its own options).",
    options=_dataset_options,
    variants=DATASET_VARIANTS,
)


# --- training --------------------------------------------------------------------------------


def _train_config():
    from uivnav.perception.train import TrainConfig

    return TrainConfig


def _train_options():
    from uivnav.perception.train import TrainConfig

    return {TrainConfig: {"widths": Opt(type=csv_or_none(int, "16,32,..."))}}


def _train(cfg) -> int:
    from uivnav.parallel.ddp import is_main_process
    from uivnav.perception.train import train

    result = train(cfg)
    if is_main_process():  # under torchrun, rank 0 reports
        print(result.report())
    return 0


def _train_command(task: str) -> Command:
    what = "monocular depth (berHu loss)" if task == "depth" else "OOI segmentation (Jaccard loss)"
    return Command(
        f"train-{task}",
        f"train the {what} U-Net on a dataset folder",
        _train_config,
        _train,
        description=f"Train the {what} U-Net with Adam and lr decay on DATA, holding out whole "
        f"sites for validation. Writes OUT/{task}.pt every epoch (plus {task}_last.pt for "
        f"resuming: rerun the same command after a crash), then {task}.onnx and "
        f"{task}_metrics.json, and prints the validation report.",
        options=_train_options,
        fixed={"task": task},
        record="command",
    )


# --- IR, evaluation, panel -------------------------------------------------------------------


@dataclass(frozen=True)
class ModelArgs:
    """The perception nets a command runs (ONNX Runtime), ours or a user's."""

    depth_model: str | None = None  # depth net: our .pt/.onnx or yours
    seg_model: str | None = None  # segmentation net: our .pt/.onnx or yours
    depth_mode: str = "metric"  # how to read a foreign depth net's output: metric|relative|inverse
    depth_scale: float | None = None  # metres per unit for relative/inverse depth
    ooi_channel: int = 0  # OOI channel of a segmentation net with several output channels
    threads: int = 2  # ONNX Runtime intra-op threads

    def load(self, required: bool = True):
        """The :class:`~uivnav.perception.infer.Perception` (None: no nets, not required)."""
        from uivnav.perception.infer import DepthSpec, Perception, SegSpec

        if self.depth_model is None and self.seg_model is None and not required:
            return None
        if self.depth_model is None or self.seg_model is None:
            raise UivnavError("give both --depth-model and --seg-model")
        return Perception.load(
            self.depth_model, self.seg_model, threads=self.threads,
            depth_spec=DepthSpec(self.depth_mode, self.depth_scale),
            seg_spec=SegSpec(self.ooi_channel),
        )  # fmt: skip


@dataclass(frozen=True)
class IrArgs:
    """``uivnav ir``: which dataset, where, and the source of depth and segmentation."""

    dataset: str  # dataset folder
    subdir: str = "ir"  # output folder inside the dataset
    max_depth: float | None = None  # IR depth scale in m (default: the source's)
    cmap: str | None = None  # OOI colormap (default: the source's, else plasma)
    models: ModelArgs = field(default_factory=ModelArgs)  # none: the ground truth


def _ir(args: IrArgs) -> int:
    from uivnav.perception.dataset import write_ir

    source = args.models.load(required=False)
    print(f"wrote {write_ir(args.dataset, source, args.subdir, args.max_depth, args.cmap)}")
    return 0


@dataclass(frozen=True)
class EvalArgs:
    """``uivnav perception-eval``: which dataset and nets."""

    data: str  # dataset folder
    usable_range: float = 10.0  # metres: depth and OOI metrics within this range
    json: str | None = None  # also write the metrics as JSON here
    models: ModelArgs = field(default_factory=ModelArgs)
    command: str = ""


def _eval(args: EvalArgs) -> int:
    from uivnav.perception.infer import evaluate_perception

    res = evaluate_perception(args.models.load(), args.data, args.usable_range)
    res["command"] = args.command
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
        bands = ", ".join(
            f"{band} m {b['too_far']:.3f}" for band, b in o["by_range_m"].items() if b["pixels"]
        )
        print(f"obstacle pixels too far by true range: {bands or 'none'}")
    if args.json:
        write_json(args.json, res)
    return 0


@dataclass(frozen=True)
class PanelArgs:
    """``uivnav perception-panel``: which dataset, nets and frames."""

    data: str  # dataset folder
    out: str = "docs/perception/stages.png"  # the picture
    frames: int = 3  # frames (rows) shown
    seed: int = 0  # which frames
    models: ModelArgs = field(default_factory=ModelArgs)

    def __post_init__(self) -> None:
        require_seed(self.seed)


def _panel(args: PanelArgs) -> int:
    from uivnav.perception.infer import stages_panel

    perception = args.models.load()
    print(f"wrote {stages_panel(perception, args.data, args.out, args.frames, args.seed)}")
    return 0


COMMANDS = (
    DATASET,
    _train_command("depth"),
    _train_command("seg"),
    Command(
        "ir",
        "write the SegDepth IR (Algorithm 1) of every frame of a dataset",
        lambda: IrArgs,
        _ir,
        description="Write DATASET/SUBDIR/ (default ir/) with the IR of each frame, from the "
        "ground-truth depth and seg, or from the frames' RGB through --depth-model/--seg-model.",
    ),
    Command(
        "perception-eval",
        "depth and OOI metrics of perception models on a dataset (ONNX Runtime path)",
        lambda: EvalArgs,
        _eval,
        description="Run the models as the vehicle does (ONNX Runtime) on every frame of DATA "
        "and print depth AbsRel / RMSE / δ<1.25, OOI IoU / F1 within the usable range (and IoU "
        "over all pixels) and obstacle-pixel depth: AbsRel, δ<1.25 and the share predicted "
        "farther than 1.25× the truth. Use a dataset made with another --seed for held-out "
        "sites; a folder without depth/ (own footage with masks) gets OOI figures only.",
        record="command",
    ),
    Command(
        "perception-panel",
        "picture of each perception stage for a few frames (RGB, depth, mask, IR, GT IR)",
        lambda: PanelArgs,
        _panel,
    ),
)
