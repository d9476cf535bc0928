"""Policy commands: ``train-policy`` (behaviour cloning) and ``dagger``."""

from __future__ import annotations

import dataclasses
import functools
import typing

from uivnav.cli.options import Command, Opt, csv_or_none


def _train_config():
    from uivnav.policy.train import TrainConfig

    return TrainConfig


def _train_options():
    from uivnav.policy.meta import IRSpec
    from uivnav.policy.train import TrainConfig

    return {
        TrainConfig: {"dataset": Opt(positional=True, metavar="DATASET_DIR")},
        IRSpec: {"max_depth_m": Opt(name="max-depth")},
    }


def _train(cfg) -> int:
    from uivnav.parallel.ddp import is_main_process
    from uivnav.policy.train import train_policy

    res = train_policy(cfg)
    if not is_main_process():  # under torchrun, rank 0 reports
        return 0
    m = res.metrics
    print(
        f"best epoch {m['epoch']}: yaw exact {m['yaw_exact']:.3f} / ±1 {m['yaw_within1']:.3f}, "
        f"pitch exact {m['pitch_exact']:.3f} / ±1 {m['pitch_within1']:.3f}"
    )
    print(f"wrote {res.policy_path} and {res.onnx_path}")
    return 0


# TrainConfig fields DAgger sets itself (DaggerConfig.__post_init__), or takes from its own
# options of the same name (seed)
_DAGGER_OWN = ("dataset", "out", "profile", "init", "resume", "epochs", "command", "progress")
_DAGGER_OWN += ("seed", "actions")


@functools.cache
def _dagger_train():
    """DaggerConfig.train (a dict of TrainConfig fields) as a dataclass of those fields."""
    from uivnav.policy.train import TrainConfig

    hints = typing.get_type_hints(TrainConfig)
    fields = [
        (
            f.name,
            hints[f.name],
            dataclasses.field(default=f.default, default_factory=f.default_factory),
        )
        for f in dataclasses.fields(TrainConfig)
        if f.init and f.name not in _DAGGER_OWN
    ]
    return dataclasses.make_dataclass("DaggerTrain", fields, frozen=True)


def _dagger_options():
    from tyro._docstrings import get_field_docstring

    from uivnav.policy.dagger import DaggerConfig
    from uivnav.policy.meta import IRSpec
    from uivnav.policy.train import TrainConfig

    train = _dagger_train()
    helps = {
        f.name: Opt(help=get_field_docstring(TrainConfig, f.name, ()))
        for f in dataclasses.fields(train)
    }
    return {
        DaggerConfig: {
            "train": Opt(
                type=train,
                default=train(),
                convert=lambda t: {f.name: getattr(t, f.name) for f in dataclasses.fields(t)},
            ),
            "site_size_m": Opt(type=csv_or_none(float, "W,H")),
        },
        train: helps,
        IRSpec: {"max_depth_m": Opt(name="max-depth")},
    }


def _dagger_config():
    from uivnav.policy.dagger import DaggerConfig

    return DaggerConfig


def _dagger(cfg) -> int:
    from uivnav.policy.dagger import format_table, run_dagger

    cfg.train.setdefault("seed", cfg.seed)  # one --seed for the flights and the training
    res = run_dagger(cfg)
    print(format_table(res.rows))
    print(f"wrote {cfg.out}/dagger.csv, {cfg.out}/dagger.json; final policy {res.policy_path}")
    return 0


COMMANDS = (
    Command(
        "train-policy",
        "train the navigation policy on labelled IR frames (behaviour cloning)",
        _train_config,
        _train,
        description="Train the two-head (yaw, pitch) policy on DATASET_DIR's labels in force "
        "with the paper's loss (λ·CCE + (1−λ)·KL on Gaussian-smoothed targets). Writes OUT/"
        "policy.pt (best epoch), policy.onnx, per-epoch checkpoints (for --resume), "
        "history.csv, metrics.json and confusion_{yaw,pitch}.png.",
        options=_train_options,
        record="command",
    ),
    Command(
        "dagger",
        "DAgger: fly the policy, have the expert label what it saw, retrain, N rounds",
        _dagger_config,
        _dagger,
        description="Each round evaluates the current policy in closed loop on fixed held-out "
        "generated sites, then flies it on new generated sites, appends the visited frames "
        "with expert labels to DATASET and fine-tunes on the aggregate. Writes OUT/dagger.csv "
        "and OUT/dagger.json (OOI fraction and collisions per round).",
        options=_dagger_options,
        record="command",
    ),
)
