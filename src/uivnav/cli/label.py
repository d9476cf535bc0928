"""Labelling commands: ``label`` (the browser GUI), ``labels stats`` and ``autolabel``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

from uivnav.cli.options import Command, Opt, csv_or_none, write_json

if TYPE_CHECKING:  # imported by _label_config(): the server is slow to import
    from uivnav.label.server import LabelServerConfig

DATASET_DIR = Opt(positional=True, metavar="DATASET_DIR")


def _repeatable(metavar: str):
    """A ``tuple[str, ...]`` option given once per value (``--allow-host a --allow-host b``)."""
    import tyro

    hint = tyro.conf.arg(metavar=metavar, help_behavior_hint="(default: none; repeatable)")
    return Annotated[tuple[str, ...], tyro.conf.UseAppendAction, hint]


@dataclass(frozen=True)
class LabelArgs:
    """``uivnav label``: the GUI server, or one picture of it."""

    server: LabelServerConfig
    screenshot: str | None = None  # save a PNG of the GUI as headless Chromium shows it, exit


def _label_config():
    from uivnav.label import server

    globals()["LabelServerConfig"] = server.LabelServerConfig  # resolves LabelArgs.server
    return LabelArgs


def _label_options():
    from uivnav.label.server import LabelServerConfig, default_annotator

    return {
        LabelServerConfig: {
            "dataset": DATASET_DIR,
            "allow_host": Opt(type=_repeatable("HOST")),
            "annotator": Opt(
                type=str | None,
                default=None,
                convert=lambda name: name or default_annotator(),
                help="your name in labels.csv (default: your login name)",
            ),
        }
    }


def _label(args) -> int:
    from dataclasses import replace

    from uivnav.label.server import screenshot, serve

    config = args.server
    if args.screenshot:
        if config.port == 8765:  # the default: a picture needs no fixed port
            config = replace(config, port=0)
        print(f"wrote {screenshot(config, Path(args.screenshot))}")
        return 0
    serve(config)
    return 0


@dataclass(frozen=True)
class StatsArgs:
    """``uivnav labels stats DATASET_DIR``."""

    dataset: str  # the dataset folder
    annotators: tuple[str, ...] | None = None  # names to compare, comma-separated (default: all)
    json: str | None = None  # also write the numbers as JSON here


def _stats(args: StatsArgs) -> int:
    from uivnav.label.labels import format_stats, labels_stats

    stats = labels_stats(Path(args.dataset), args.annotators)
    print(format_stats(stats))
    if args.json:
        write_json(args.json, stats)
    return 0


def _autolabel_config():
    from uivnav.label.expert import AutolabelConfig

    return AutolabelConfig


def _autolabel_options():
    from uivnav.label.expert import AutolabelConfig, ExpertConfig

    return {
        AutolabelConfig: {"dataset": DATASET_DIR, "use_attitude": Opt(name="attitude")},
        ExpertConfig: {"target_altitude_m": Opt(name="target-altitude")},
    }


def _autolabel(cfg) -> int:
    from uivnav.label.expert import autolabel

    result = autolabel(cfg)
    for problem in result["problems"][:20]:
        print(f"  skipped: {problem}")
    print(
        f"labelled {result['labelled']} frames ({result['already']} already had an expert "
        f"label, {len(result['problems'])} problem(s)) in {result['labels_file']}"
    )
    return 0


COMMANDS = (
    Command(
        "label",
        "label IR frames of a dataset in the browser (yaw and pitch classes)",
        _label_config,
        _label,
        description="Serve the labelling GUI for DATASET_DIR on HOST:PORT. Labels are appended "
        "to DATASET_DIR/labels.csv at once; restarting resumes at your first unlabelled frame.",
        options=_label_options,
    ),
    Command(
        "labels stats",
        "labels per annotator, unreadable lines, agreement between annotators",
        lambda: StatsArgs,
        _stats,
        description="Counts and class histograms per annotator, the lines of labels.csv that "
        "could not be read, and for each pair of annotators the share of frames where they "
        "agree exactly and within ±1 class per axis, with Cohen's kappa.",
        options=lambda: {
            StatsArgs: {"dataset": DATASET_DIR, "annotators": Opt(type=csv_or_none(str))}
        },
    ),
    Command(
        "autolabel",
        "label every frame of a dataset with the programmed expert (source expert)",
        _autolabel_config,
        _autolabel,
        description="Append an expert label (annotator 'expert') to DATASET_DIR/labels.csv for "
        "every frame it has not labelled yet, judged from the frame's ground-truth depth and "
        "segmentation; an interrupted run continues where it stopped.",
        options=_autolabel_options,
    ),
)
