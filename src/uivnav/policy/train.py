"""Behaviour cloning: train the policy on labelled IR frames (Adam, lr 1e-3, batch 32).

Output folder: ``checkpoints/epoch_NNN.pt`` after every epoch (weights + optimizer, for
``resume``), ``policy.pt`` (the epoch with the best mean exact validation accuracy),
``policy.onnx`` (its export), ``history.csv``, ``metrics.json`` and one confusion-matrix PNG
per axis. Epoch ``e`` shuffles, flips and drops out with seeds derived from ``(seed, e)``, so a
resumed run ends with the same weights as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from uivnav.actions import N_CLASSES, ActionTable
from uivnav.errors import TORCH_SEED_MAX, UivnavError, require_seed
from uivnav.parallel.ddp import setup
from uivnav.perception.finetune import calibrate_batchnorm
from uivnav.policy.data import PolicyData, flip_batch, load_dataset, split
from uivnav.policy.loss import LossConfig, policy_loss
from uivnav.policy.meta import DecisionRule, choose_classes
from uivnav.policy.model import (
    BACKBONES,
    DEFAULT_BACKBONE,
    IRSpec,
    PolicyConfig,
    PolicyMeta,
    PolicyNet,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from uivnav.policy.onnx_policy import policy_from_onnx

PROFILES = {
    "tiny": {"backbone": "small_cnn", "epochs": 2},
    "quick": {"backbone": DEFAULT_BACKBONE, "epochs": 15},
    "paper": {"backbone": "resnet50", "epochs": 100},
}


log = logging.getLogger(__name__)
# a resumed run must keep these settings
RESUME_SETTINGS = ("batch_size", "lr", "flip", "seed", "annotator", "loss", "decision")


@dataclass
class TrainConfig:
    """Behaviour-cloning run. ``backbone``/``epochs`` of None take the profile's value."""

    dataset: str  # dataset folder with labels.csv
    out: str = "runs/policy"  # output folder
    profile: str = "quick"  # tiny (tests), quick (small backbone, 2 CPU cores), paper (ResNet-50)
    # small_cnn | mobilenet_v3_small | resnet18 | resnet50 (default: the profile's)
    backbone: str | None = None
    epochs: int | None = None  # default: the profile's (tiny 2, quick 15, paper 100)
    batch_size: int = 32  # frames per batch
    lr: float = 1e-3  # Adam learning rate
    device: str = "cpu"  # cpu | cuda
    seed: int = 0  # split, initialisation and shuffling seed
    val_fraction: float = 0.25  # held-out share (whole worlds)
    flip: bool = False  # mirror frames + yaw labels; only for mirror-symmetric labellers
    # the policy also takes the vehicle's pitch (frames.csv pitch_deg), as a diver feels it
    attitude: bool = True
    bf16: bool = False  # bfloat16 autocast
    resume: bool = False  # continue from OUT's last epoch
    init: str | None = None  # fine-tune from this policy: a checkpoint (.pt) or an export (.onnx)
    annotator: str | None = None  # train on this annotator's labels only (default: all)
    loss: LossConfig = field(default_factory=LossConfig)
    # how each head's probabilities become the class flown (kept in the policy's metadata)
    decision: DecisionRule = field(default_factory=DecisionRule)
    ir: IRSpec = field(default_factory=IRSpec)
    actions: ActionTable = field(default_factory=ActionTable)
    threads: int | None = None  # torch CPU threads
    command: str = ""
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        require_seed(self.seed, top=TORCH_SEED_MAX)
        if self.profile not in PROFILES:
            raise UivnavError(f"unknown profile {self.profile!r}; choose from {tuple(PROFILES)}")
        preset = PROFILES[self.profile]
        if self.backbone is None:
            self.backbone = preset["backbone"]
        if self.epochs is None:
            self.epochs = preset["epochs"]
        if self.backbone not in BACKBONES:
            raise UivnavError(f"unknown policy backbone {self.backbone!r}; choose from {BACKBONES}")
        if not 1 <= self.epochs <= 10000:
            raise UivnavError(f"epochs must be in 1..10000, got {self.epochs}")
        if not 1 <= self.batch_size <= 4096:
            raise UivnavError(f"batch_size must be in 1..4096, got {self.batch_size}")
        if not 0 < self.lr < 1:
            raise UivnavError(f"lr must be in (0, 1), got {self.lr}")
        if not 0 < self.val_fraction < 1:
            raise UivnavError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.device not in ("cpu", "cuda"):
            raise UivnavError(f"device must be 'cpu' or 'cuda', got {self.device!r}")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise UivnavError("device 'cuda' requested but no CUDA GPU is available")
        if self.threads is not None and not 1 <= self.threads <= 256:
            raise UivnavError(f"threads must be in 1..256, got {self.threads}")
        if self.resume and self.init:
            raise UivnavError("use either resume (continue this run) or init (fine-tune), not both")


@dataclass
class TrainResult:
    policy_path: Path
    onnx_path: Path
    metrics: dict
    history: list[dict]


def evaluate(
    model: PolicyNet,
    data: PolicyData,
    loss_cfg: LossConfig,
    device: str,
    decision: DecisionRule | None = None,
) -> dict:
    """Validation loss and per-axis accuracy (exact and within ±1 class) of the classes the
    ``decision`` rule flies (default: :class:`DecisionRule`'s), plus those classes."""
    decision = decision or DecisionRule()
    model.eval()
    preds = {"yaw": [], "pitch": []}
    total, n = 0.0, len(data)
    with torch.no_grad():
        for i in range(0, n, 256):
            x = torch.from_numpy(data.ir[i : i + 256]).to(device)
            yl, pl = model(x, _attitude(data, slice(i, i + 256), model.config, device))
            y = torch.from_numpy(data.yaw[i : i + 256]).to(device)
            p = torch.from_numpy(data.pitch[i : i + 256]).to(device)
            total += float(policy_loss(yl, pl, y, p, loss_cfg)) * len(y)
            for axis, logits in (("yaw", yl), ("pitch", pl)):
                probs = torch.softmax(logits.float(), 1).cpu().numpy()
                preds[axis].append(choose_classes(probs, getattr(decision, axis)))
    out = {"val_loss": total / n}
    for axis, truth in (("yaw", data.yaw), ("pitch", data.pitch)):
        pred = np.concatenate(preds[axis])
        out[f"{axis}_exact"] = float((pred == truth).mean())
        out[f"{axis}_within1"] = float((np.abs(pred - truth) <= 1).mean())
        out[f"_{axis}_pred"] = pred
    return out


def _attitude(data: PolicyData, idx, config: PolicyConfig, device) -> torch.Tensor | None:
    """The pitch input of frames ``idx`` for a policy that takes it, else None."""
    if not config.attitude:
        return None
    return torch.from_numpy(np.ascontiguousarray(data.attitude[idx])).reshape(-1, 1).to(device)


def confusion(truth: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Counts ``[true class, predicted class]``."""
    m = np.zeros((N_CLASSES, N_CLASSES), np.int64)
    np.add.at(m, (truth, pred), 1)
    return m


def save_confusion_png(path: Path, matrix: np.ndarray, labels: list[str], title: str) -> None:
    """Row-normalised confusion matrix with counts, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = matrix.sum(1, keepdims=True)
    frac = np.divide(matrix, rows, out=np.zeros(matrix.shape), where=rows > 0)
    fig, ax = plt.subplots(figsize=(5.2, 4.6), dpi=110)
    im = ax.imshow(frac, cmap="Blues", vmin=0, vmax=1)
    for (r, c), v in np.ndenumerate(matrix):
        ax.text(c, r, str(v), ha="center", va="center", fontsize=7,
                color="white" if frac[r, c] > 0.5 else "black")  # fmt: skip
    ax.set_xticks(range(N_CLASSES), labels, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(N_CLASSES), labels, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("label")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046, label="share of row")
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, format="png")
    plt.close(fig)
    os.replace(tmp, path)


def _load_init(path: Path):
    """The policy to fine-tune from (a checkpoint, or an export such as the shipped
    ``policy.onnx``); a file that is neither is a one-line error."""
    try:
        return policy_from_onnx(path) if path.suffix == ".onnx" else load_checkpoint(path)
    except UivnavError as exc:
        reason = str(exc)
        if "\n" in reason:  # torch's multi-line advice on a file weights_only loading refuses
            reason = f"{str(path)!r} is not a policy checkpoint (torch cannot load it safely)"
        raise UivnavError(f"cannot fine-tune (init): {reason}") from None


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _latest_epoch(ckpt_dir: Path) -> Path | None:
    found = sorted(ckpt_dir.glob("epoch_*.pt"))
    return found[-1] if found else None


def train_policy(cfg: TrainConfig) -> TrainResult:
    """Run behaviour cloning; returns the best checkpoint, its ONNX export and metrics."""
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    ctx = setup(cfg.device)  # under torchrun: one share of every batch (docs/scale-out.md)
    progress = cfg.progress and ctx.main
    out = Path(cfg.out)
    ckpt_dir = out / "checkpoints"
    start_epoch, history, best, payload, source = 0, [], None, None, None
    if cfg.resume:
        source = _latest_epoch(ckpt_dir)
        if source is None:
            raise UivnavError(f"nothing to resume: {str(ckpt_dir)!r} holds no epoch checkpoints")
        payload = read_checkpoint(source)
        start_epoch = int(payload["epoch"])
        history = list(payload.get("history", []))
        best = payload.get("best")
    elif _latest_epoch(ckpt_dir) is not None:
        raise UivnavError(
            f"{str(out)!r} already holds a training run; continue it with resume (--resume) or "
            "choose a new output folder"
        )
    if cfg.init:
        source = Path(cfg.init)
    if source is not None:
        model, src_meta = load_checkpoint(source) if cfg.resume else _load_init(source)
        ir_spec, actions = src_meta.ir, src_meta.actions
        if cfg.resume and src_meta.config.backbone != cfg.backbone:
            raise UivnavError(
                f"cannot resume {str(source)!r}: it is a {src_meta.config.backbone} policy, "
                f"this run asks for {cfg.backbone}"
            )
    else:
        ir_spec, actions = cfg.ir, cfg.actions
    data = load_dataset(cfg.dataset, ir_spec, cfg.annotator, progress=progress)
    unknown = ~np.isfinite(data.attitude)
    if unknown.any() and (model.config.attitude if source is not None else cfg.attitude):
        # e.g. footage without its attitude log
        log.warning(
            "%d of %d labelled frames have no pitch (frames.csv pitch_deg): taken as level, as "
            "a standard BlueROV2 (which cannot pitch) flies",
            int(unknown.sum()),
            len(data),
        )
    data.attitude[unknown] = 0.0
    train, val = (
        data.subset(i) for i in split(data, cfg.val_fraction, np.random.default_rng(cfg.seed))
    )
    h, w = data.ir.shape[1:3]
    if source is None:
        torch.manual_seed(cfg.seed)
        config = PolicyConfig(backbone=cfg.backbone, height=h, width=w, attitude=cfg.attitude)
        model = PolicyNet(config)
    elif (model.config.height, model.config.width) != (h, w):
        raise UivnavError(
            f"{str(source)!r} takes {model.config.width}×{model.config.height} IR, the dataset "
            f"has {w}×{h}"
        )
    elif model.config.attitude != cfg.attitude:
        takes = "takes" if model.config.attitude else "does not take"
        raise UivnavError(
            f"{str(source)!r} {takes} the vehicle's pitch as an input; train it with "
            f"attitude={model.config.attitude} (--{'' if model.config.attitude else 'no-'}attitude)"
        )
    if source is not None and source.suffix == ".onnx" and not cfg.resume:
        # training mode normalises by batch statistics: give the unfolded BatchNorms those of
        # the training frames, or the first batches would compute another function
        chunks = range(0, len(train), 256)
        calibrate_batchnorm(model, (torch.from_numpy(train.ir[i : i + 256]) for i in chunks))
    device = ctx.device
    model.to(device)
    net_ddp = ctx.wrap(model)  # model itself for one process
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    if payload is not None:
        opt.load_state_dict(payload["optimizer"])

    n_val_groups = len(np.unique(val.groups))
    training = {
        "command": cfg.command,
        "dataset": str(cfg.dataset),
        "data": {"train_frames": len(train), "val_frames": len(val), "val_groups": n_val_groups},
        "profile": cfg.profile,
        "epochs": cfg.epochs,
        "batch_size": cfg.batch_size,
        "lr": cfg.lr,
        "optimizer": "adam",
        "flip": cfg.flip,
        "bf16": cfg.bf16,
        "seed": cfg.seed,
        "init": cfg.init,
        "annotator": cfg.annotator,
        "loss": cfg.loss.to_dict(),
        "decision": cfg.decision.to_dict(),
    }
    if cfg.resume:  # a resumed run must continue the same training, or its weights differ
        stored = src_meta.training
        changed = [k for k in RESUME_SETTINGS if k in stored and stored[k] != training[k]]
        if changed:
            was = ", ".join(f"{k}={stored[k]!r} (now {training[k]!r})" for k in changed)
            raise UivnavError(f"cannot resume {str(source)!r} with other settings: {was}")
    meta = PolicyMeta(model.config, ir_spec, actions, training, {}, cfg.decision)
    n = len(train)
    for epoch in range(start_epoch, cfg.epochs):
        gen = torch.Generator().manual_seed(cfg.seed * 100003 + epoch)
        torch.manual_seed(cfg.seed * 100003 + epoch)
        order = torch.randperm(n, generator=gen)
        flips = torch.rand(n, generator=gen) < 0.5
        model.train()
        running, seen = 0.0, 0
        bar = tqdm(
            ctx.batches(n, cfg.batch_size),
            desc=f"epoch {epoch + 1}/{cfg.epochs}",
            unit="batch",
            disable=not progress,
            leave=False,
        )
        for i in bar:
            batch = order[i : i + cfg.batch_size]
            idx = ctx.rows(batch)
            x = torch.from_numpy(train.ir[idx.numpy()])
            yaw = torch.from_numpy(train.yaw[idx.numpy()])
            pitch = torch.from_numpy(train.pitch[idx.numpy()])
            attitude = _attitude(train, idx.numpy(), model.config, device)
            if cfg.flip:
                x, yaw = flip_batch(x, yaw, flips[idx])
            x, yaw, pitch = x.to(device), yaw.to(device), pitch.to(device)
            with _autocast(cfg):
                yl, pl = net_ddp(x, attitude)
            loss = policy_loss(yl, pl, yaw, pitch, cfg.loss) * ctx.share(len(idx))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            running += ctx.mean_value(loss) * len(batch)
            seen += len(batch)
            bar.set_postfix(loss=f"{running / seen:.3f}")
        if not ctx.main:  # rank 0 alone evaluates and writes; the others wait for its files
            ctx.barrier()
            continue
        ev = evaluate(model, val, cfg.loss, device, cfg.decision)
        row = {"epoch": epoch + 1, "train_loss": running / seen}
        row |= {k: v for k, v in ev.items() if not k.startswith("_")}
        history.append(row)
        score = (row["yaw_exact"] + row["pitch_exact"]) / 2
        if best is None or score >= best["score"]:
            best = {"score": score, "epoch": epoch + 1}
            meta.metrics = dict(row)
            save_checkpoint(out / "policy.pt", model, meta)
        meta_epoch = replace(meta, metrics=dict(row))
        save_checkpoint(
            ckpt_dir / f"epoch_{epoch + 1:03d}.pt",
            model,
            meta_epoch,
            optimizer=opt.state_dict(),
            epoch=epoch + 1,
            history=history,
            best=best,
        )
        if progress:
            tqdm.write(
                f"epoch {epoch + 1}: train loss {row['train_loss']:.3f}, val loss "
                f"{row['val_loss']:.3f}, yaw {row['yaw_exact']:.2f}/{row['yaw_within1']:.2f}, "
                f"pitch {row['pitch_exact']:.2f}/{row['pitch_within1']:.2f} (exact/±1)"
            )
        ctx.barrier()
    if not ctx.main:  # under torchrun: rank 0 exports and reports
        return TrainResult(out / "policy.pt", out / "policy.onnx", {}, history)

    from uivnav.policy.onnx_policy import export_onnx

    best_model, best_meta = load_checkpoint(out / "policy.pt")
    best_ev = evaluate(best_model, val, cfg.loss, "cpu", cfg.decision)
    _confusions(out, val, best_ev, actions, best["epoch"])
    onnx_path = export_onnx(best_model, best_meta, out / "policy.onnx")
    pd.DataFrame(history).to_csv(out / "history.csv.tmp", index=False)
    os.replace(out / "history.csv.tmp", out / "history.csv")
    summary = {"best_epoch": best["epoch"], **best_meta.metrics, "training": best_meta.training}
    _write_text(out / "metrics.json", json.dumps(summary, indent=2) + "\n")
    return TrainResult(out / "policy.pt", onnx_path, best_meta.metrics, history)


def _confusions(out: Path, val: PolicyData, ev: dict, actions: ActionTable, epoch: int) -> None:
    for axis, truth, labels in (
        ("yaw", val.yaw, actions.yaw_labels()),
        ("pitch", val.pitch, actions.pitch_labels()),
    ):
        m = confusion(truth, ev[f"_{axis}_pred"])
        title = (
            f"{axis}: exact {ev[f'{axis}_exact']:.2f}, within ±1 {ev[f'{axis}_within1']:.2f} "
            f"(epoch {epoch}, {len(truth)} val frames)"
        )
        save_confusion_png(out / f"confusion_{axis}.png", m, labels, title)


def _autocast(cfg: TrainConfig):
    if cfg.bf16:
        return torch.autocast(device_type=cfg.device, dtype=torch.bfloat16)
    return contextlib.nullcontext()
