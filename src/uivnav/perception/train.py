"""Training of the depth and segmentation nets: Adam, lr decay, per-epoch checkpoints, resume.

Each epoch ends by writing two files atomically into the output folder: ``{task}_last.pt``
(weights, optimizer and scheduler state, history — what resuming needs) and then ``{task}.pt``
(the self-describing model checkpoint). Rerunning the same command after a crash continues
from the last finished epoch. Validation uses a split by site, never by frame. At the end,
:func:`train` exports ``{task}.onnx`` and writes ``{task}_metrics.json``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from uivnav.errors import TORCH_SEED_MAX, UivnavError, require_seed
from uivnav.parallel.ddp import Dist, is_main_process, setup
from uivnav.perception.infer import ObstacleDepthMetrics
from uivnav.perception.losses import berhu_loss, gradient_matching_loss, soft_jaccard_loss
from uivnav.perception.nets import (
    KINDS,
    PRESETS,
    Checkpoint,
    NetConfig,
    UNet,
    atomic_torch_save,
    build,
    preset,
    read_checkpoint,
    save_checkpoint,
)
from uivnav.perception.tensors import Tensors

USABLE_RANGE_M = 10.0
LOG_FLOOR_M = 0.01  # depths are clamped to this before the log (log-berhu)
PRESET_EPOCHS = {"tiny": 2, "quick": 15, "paper": 100}
LR_DECAYS = ("cosine", "step", "none")
# "berhu+grad": + the scale-and-shift-invariant gradient term; "log-berhu": berHu on log depth,
# so an error counts relative to the true range (a metre at 3 m as much as 3 m at 9 m)
DEPTH_LOSSES = ("berhu", "berhu+grad", "log-berhu")


@dataclass(frozen=True)
class TrainConfig:
    """One training run of the depth or segmentation net; defaults run the ``quick`` depth net."""

    task: str = "depth"
    data: str | None = None  # dataset folder (DESIGN.md format)
    out: str = "runs/perception"  # output folder
    preset: str = "quick"  # net size: tiny (tests), quick (2 CPU cores), paper (GPU)
    widths: tuple[int, ...] | None = None  # override the preset's net widths …
    stem_stride: int | None = None  # … and stem stride
    epochs: int | None = None  # None: the preset's
    batch_size: int = 32  # frames per batch
    lr: float = 1e-3  # Adam learning rate
    lr_decay: str = "cosine"  # cosine to lr·min_lr_factor, or ×0.1 at 50 % and 75 % ("step")
    min_lr_factor: float = 0.01  # cosine decay ends at lr × this
    val_fraction: float = 0.2  # share of sites held out
    ooi: str | None = None  # keep only frames of this OOI kind (seg nets are per OOI kind)
    max_frames: int | None = None  # use at most this many frames
    seed: int = 0  # split, initialisation and shuffling seed
    bf16: bool = False  # bfloat16 autocast of the forward pass
    device: str = "cpu"  # cpu | cuda
    threads: int | None = None  # torch CPU threads
    restart: bool = False  # ignore an existing {task}_last.pt
    init: str | None = None  # start from this .pt/.onnx net of ours (fine-tuning; frozen BN)
    augment: bool = False  # photometric camera-response augmentation (perception/augment.py)
    depth_loss: str = "berhu"  # berhu (metres) | berhu+grad (+ MiDaS gradient term) | log-berhu
    grad_weight: float = 1.0  # weight of the gradient-matching term (--depth-loss berhu+grad)
    obstacle_weight: float = 1.0  # depth loss: each obstacle pixel (seg 2) counts this many times
    progress: bool = True  # progress bar on stderr
    usable_range_m: float = USABLE_RANGE_M  # range of the validation metrics, m
    command: str = ""

    def __post_init__(self) -> None:
        require_seed(self.seed, top=TORCH_SEED_MAX)
        if self.task not in KINDS:
            raise UivnavError(f"task must be one of {KINDS}, got {self.task!r}")
        if self.preset not in PRESETS:
            raise UivnavError(f"unknown preset {self.preset!r}; choose one of {sorted(PRESETS)}")
        if self.epochs is not None and self.epochs < 1:
            raise UivnavError(f"epochs must be ≥ 1, got {self.epochs}")
        if self.batch_size < 1:
            raise UivnavError(f"batch_size must be ≥ 1, got {self.batch_size}")
        if not self.lr > 0:
            raise UivnavError(f"lr must be positive, got {self.lr}")
        if self.lr_decay not in LR_DECAYS:
            raise UivnavError(f"lr_decay must be one of {LR_DECAYS}, got {self.lr_decay!r}")
        if not 0 < self.min_lr_factor <= 1:
            raise UivnavError(f"min_lr_factor must be in (0, 1], got {self.min_lr_factor}")
        if not 0 < self.val_fraction < 1:
            raise UivnavError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.max_frames is not None and self.max_frames < 2:
            raise UivnavError(f"max_frames must be ≥ 2, got {self.max_frames}")
        if self.device not in ("cpu", "cuda"):
            raise UivnavError(f"device must be 'cpu' or 'cuda', got {self.device!r}")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise UivnavError("device 'cuda' requested but no CUDA GPU is available")
        if self.threads is not None and self.threads < 1:
            raise UivnavError(f"threads must be ≥ 1, got {self.threads}")
        if self.depth_loss not in DEPTH_LOSSES:
            raise UivnavError(f"depth_loss must be one of {DEPTH_LOSSES}, got {self.depth_loss!r}")
        w = self.grad_weight
        if not (isinstance(w, int | float) and math.isfinite(w) and 0 <= w <= 100):
            raise UivnavError(f"grad_weight must be a number in [0, 100], got {w!r}")
        w = self.obstacle_weight
        if not (isinstance(w, int | float) and math.isfinite(w) and 1 <= w <= 100):
            raise UivnavError(f"obstacle_weight must be a number in [1, 100], got {w!r}")

    @property
    def n_epochs(self) -> int:
        return self.epochs if self.epochs is not None else PRESET_EPOCHS[self.preset]


@dataclass
class TrainResult:
    checkpoint: Path
    metrics: dict
    history: list[dict]
    onnx: Path | None = None

    def report(self) -> str:
        """The validation report printed at the end of training."""
        m = self.metrics
        lines = [f"checkpoint {self.checkpoint}" + (f", ONNX {self.onnx}" if self.onnx else "")]
        if "abs_rel" in m:
            lines.append(
                f"held-out depth within {m['usable_range_m']:g} m: AbsRel {m['abs_rel']:.3f}, "
                f"RMSE {m['rmse_m']:.3f} m, δ<1.25 {m['delta1']:.3f}"
            )
        elif "iou" in m:
            near = f"within {m['usable_range_m']:g} m" if m.get("usable_range_m") else "all pixels"
            lines.append(
                f"held-out OOI {near}: IoU {m['iou']:.3f}, F1 {m['f1']:.3f} "
                f"(all pixels: IoU {m['iou_all']:.3f}, F1 {m['f1_all']:.3f})"
            )
        return "\n".join(lines)


# --- metrics ---------------------------------------------------------------------------------


class DepthMetrics:
    """Pixel-pooled AbsRel, RMSE and δ<1.25 over ground truth in (0, usable_range_m]."""

    def __init__(self, usable_range_m: float = USABLE_RANGE_M) -> None:
        self.usable = usable_range_m
        self.n = 0
        self.abs_rel = self.sq = self.delta1 = 0.0

    def add(self, pred: torch.Tensor, gt: torch.Tensor) -> None:
        valid = (gt > 0) & (gt <= self.usable)
        p = pred[valid].double().clamp_min(1e-3)
        g = gt[valid].double()
        self.n += int(g.numel())
        self.abs_rel += float(((p - g).abs() / g).sum())
        self.sq += float(((p - g) ** 2).sum())
        self.delta1 += float((torch.maximum(p / g, g / p) < 1.25).sum())

    def summary(self) -> dict:
        n = max(self.n, 1)
        return {
            "abs_rel": self.abs_rel / n,
            "rmse_m": math.sqrt(self.sq / n),
            "delta1": self.delta1 / n,
            "usable_range_m": self.usable,
            "pixels": self.n,
        }


class SegMetrics:
    """Pixel-pooled OOI IoU, F1, precision and recall (prediction: logit > 0).

    With ground-truth depth given, ``iou``/``f1``/… count only pixels within the usable range
    (the far end fades into the veiling light, where no OOI can be seen) and ``iou_all`` /
    ``f1_all`` count every pixel; without depth all of them count every pixel.
    """

    def __init__(self, usable_range_m: float = USABLE_RANGE_M) -> None:
        self.usable = usable_range_m
        self.near = np.zeros(3, np.int64)  # tp, fp, fn
        self.all = np.zeros(3, np.int64)
        self.ranged = False

    @staticmethod
    def _counts(p: torch.Tensor, t: torch.Tensor) -> np.ndarray:
        return np.array([int((p & t).sum()), int((p & ~t).sum()), int((~p & t).sum())])

    def add(self, logits: torch.Tensor, gt: torch.Tensor, depth_m: torch.Tensor | None = None):
        p = logits > 0
        t = gt > 0.5
        counts = self._counts(p, t)
        self.all += counts
        if depth_m is None:
            self.near += counts
        else:
            self.ranged = True
            near = depth_m <= self.usable
            self.near += self._counts(p & near, t & near)

    @staticmethod
    def _scores(c: np.ndarray) -> dict:
        tp, fp, fn = (int(v) for v in c)
        return {
            "iou": tp / max(tp + fp + fn, 1),
            "f1": 2 * tp / max(2 * tp + fp + fn, 1),
            "precision": tp / max(tp + fp, 1),
            "recall": tp / max(tp + fn, 1),
        }

    def summary(self) -> dict:
        out = self._scores(self.near)
        whole = self._scores(self.all)
        out["iou_all"], out["f1_all"] = whole["iou"], whole["f1"]
        out["usable_range_m"] = self.usable if self.ranged else None
        return out


@torch.no_grad()
def evaluate(
    model: UNet,
    data: Tensors,
    batch_size: int = 32,
    usable_range_m: float = USABLE_RANGE_M,
    device: str = "cpu",
) -> dict:
    """Validation metrics of ``model`` on ``data`` (float32, eval mode)."""
    was_training = model.training
    model.eval()
    depth = model.config.kind == "depth"
    acc = DepthMetrics(usable_range_m) if depth else SegMetrics(usable_range_m)
    scored = depth and data.obstacle is not None
    obstacles = ObstacleDepthMetrics(usable_range_m) if scored else None
    for start in range(0, len(data), batch_size):
        idx = torch.arange(start, min(start + batch_size, len(data)))
        x, y, obstacle = data.batch(idx, device=device)
        if depth:
            pred = model(x)
            acc.add(pred, y)
            if obstacles is not None:
                obstacles.add(pred.float().cpu().numpy(), y.cpu().numpy(), obstacle.cpu().numpy())
        else:
            d = None if data.depth_m is None else data.depth_m[idx].to(device).float()
            acc.add(model(x), y, d)
    model.train(was_training)
    summary = acc.summary()
    if obstacles is not None:
        o = obstacles.summary()
        summary.update({f"obstacle_{k}": o[k] for k in ("abs_rel", "delta1", "too_far")})
    return summary


# --- the loop --------------------------------------------------------------------------------


def _loss(
    kind: str,
    out: torch.Tensor,
    y: torch.Tensor,
    ctx: Dist,
    cfg: TrainConfig | None = None,
    obstacle: torch.Tensor | None = None,
) -> torch.Tensor:
    """The loss of this process's share, scaled so that the data-parallel average of the
    gradients is the global batch's (one process: the plain loss). With ``cfg.depth_loss``
    "berhu+grad" the depth loss adds ``cfg.grad_weight`` × the scale-and-shift-invariant
    gradient-matching term over pixels within 1.5 × the usable range; "log-berhu" takes berHu
    of log depth over pixels with a true depth. The berHu term counts each ``obstacle`` pixel
    ``cfg.obstacle_weight`` times (obstacles are a few per cent of the pixels, and their depth
    is what the safety layer acts on)."""
    out = out.float()
    if kind != "depth":
        return soft_jaccard_loss(out, y, batch_sum=ctx.all_sum)
    depth_loss = "berhu" if cfg is None else cfg.depth_loss
    pred, target, mask = out, y, None
    if depth_loss == "log-berhu":
        pred, target, mask = out.clamp_min(LOG_FLOOR_M).log(), y.clamp_min(LOG_FLOOR_M).log(), y > 0
    weight = None
    if obstacle is not None and cfg is not None and cfg.obstacle_weight != 1:
        weight = 1.0 + (cfg.obstacle_weight - 1.0) * obstacle.float()
    loss = berhu_loss(pred, target, mask, batch_max=ctx.max, weight=weight)
    if depth_loss == "berhu+grad":
        near = (y > 0) & (y <= 1.5 * cfg.usable_range_m)
        loss = loss + cfg.grad_weight * gradient_matching_loss(out, y, near)
    return loss * ctx.share(len(y))


def _lr_lambda(cfg: TrainConfig) -> Callable[[int], float]:
    n = cfg.n_epochs

    def factor(epoch: int) -> float:
        if cfg.lr_decay == "cosine":
            t = min(epoch / max(n - 1, 1), 1.0)
            return cfg.min_lr_factor + (1 - cfg.min_lr_factor) * 0.5 * (1 + math.cos(math.pi * t))
        if cfg.lr_decay == "step":
            return 0.1 ** sum(epoch >= m for m in (math.ceil(0.5 * n), math.ceil(0.75 * n)))
        return 1.0

    return factor


def _last_path(out: Path, task: str) -> Path:
    return out / f"{task}_last.pt"


def fit(
    cfg: TrainConfig,
    net: NetConfig,
    train_data: Tensors,
    val_data: Tensors,
    info: dict | None = None,
    ooi: str | None = None,
    callback: Callable[[int, dict], None] | None = None,
) -> TrainResult:
    """Train ``net`` on preloaded tensors, checkpointing every epoch; resume if possible.

    ``info`` (data sizes, sites …) goes into the checkpoint's ``train`` record. ``callback(epoch,
    record)`` runs after each epoch's checkpoints are on disk (epochs count from 1).
    """
    if net.kind != cfg.task:
        raise UivnavError(f"net kind {net.kind!r} differs from task {cfg.task!r}")
    if len(train_data) == 0 or len(val_data) == 0:
        raise UivnavError(
            f"need training and validation frames, got {len(train_data)} and {len(val_data)}"
        )
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    ctx = setup(cfg.device)  # under torchrun: one share of every batch (docs/scale-out.md)
    device = ctx.device
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    model = build(net, cfg.seed)
    if cfg.init:  # fine-tuning: the architecture is the init net's (train() takes it from there)
        from uivnav.perception.finetune import init_weights

        model.load_state_dict(init_weights(cfg.init, cfg.task)[1])
    model = model.to(device)
    optim = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(optim, _lr_lambda(cfg))
    history: list[dict] = []
    start_epoch = 0
    last = _last_path(out, cfg.task)
    if last.exists() and not cfg.restart:
        start_epoch, history = _resume(last, model, optim, sched, net, cfg)
    record = {
        **(info or {}),
        "command": cfg.command,
        "config": asdict(cfg),
        "loss": cfg.depth_loss if cfg.task == "depth" else "soft_jaccard",
        "optimizer": "adam",
        "n_train": len(train_data),
        "n_val": len(val_data),
    }
    model_path = out / f"{cfg.task}.pt"
    n = len(train_data)
    net_ddp = ctx.wrap(model)  # model itself for one process
    progress = cfg.progress and ctx.main
    for epoch in range(start_epoch, cfg.n_epochs):
        model.train()
        if cfg.init:
            from uivnav.perception.finetune import freeze_batchnorm

            freeze_batchnorm(model)
        gen = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
        order = torch.randperm(n, generator=gen)
        flips = torch.rand(n, generator=gen) < 0.5
        total, seen = 0.0, 0
        bar = tqdm(
            ctx.batches(n, cfg.batch_size),
            desc=f"{cfg.task} epoch {epoch + 1}/{cfg.n_epochs}",
            disable=not progress,
            leave=False,
        )
        for start in bar:
            batch = order[start : start + cfg.batch_size]
            idx = ctx.rows(batch)
            x, y, obstacle = train_data.batch(idx, flips[idx], device)
            if cfg.augment:
                from uivnav.perception.augment import camera_response

                x = camera_response(x, gen)
            with torch.autocast(cfg.device, dtype=torch.bfloat16, enabled=cfg.bf16):
                pred = net_ddp(x)
            loss = _loss(cfg.task, pred, y, ctx, cfg, obstacle)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()
            total += ctx.mean_value(loss) * len(batch)
            seen += len(batch)
            bar.set_postfix(loss=f"{total / seen:.4f}")
        lr = optim.param_groups[0]["lr"]
        sched.step()
        if not ctx.main:  # rank 0 alone evaluates and writes; the others wait for its files
            ctx.barrier()
            continue
        metrics = evaluate(model, val_data, cfg.batch_size, cfg.usable_range_m, device)
        history.append({"epoch": epoch + 1, "train_loss": total / seen, "lr": lr, **metrics})
        if progress:
            tqdm.write(f"{cfg.task} epoch {epoch + 1}: " + _fmt(history[-1]))
        done = Checkpoint(
            net,
            ooi,
            train={**record, "epochs_done": epoch + 1, "history": history},
            metrics=metrics,
        )
        state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
        atomic_torch_save(
            {
                **done.metadata(),
                "state_dict": state,
                "optimizer": optim.state_dict(),
                "scheduler": sched.state_dict(),
                "epoch": epoch + 1,
            },
            last,
        )
        save_checkpoint(model_path, model, done)
        if callback is not None:
            callback(epoch + 1, history[-1])
        ctx.barrier()
    if ctx.main and not model_path.exists():  # a finished run whose model file was removed
        done = Checkpoint(
            net, ooi, train={**record, "epochs_done": start_epoch, "history": history}
        )
        save_checkpoint(model_path, model, done.with_metrics(history[-1] if history else {}))
    metrics = history[-1] if history else {}
    return TrainResult(model_path, {k: v for k, v in metrics.items() if k != "lr"}, history)


RESUME_KEYS = (
    "data", "ooi", "max_frames", "val_fraction", "seed", "batch_size", "lr", "init", "augment",
    "depth_loss", "grad_weight", "obstacle_weight",
)  # fmt: skip


def _resume(
    last: Path, model: UNet, optim, sched, net: NetConfig, cfg: TrainConfig
) -> tuple[int, list[dict]]:
    raw = read_checkpoint(last)
    try:
        saved = Checkpoint.from_metadata(raw, str(last)).config
        if saved != net:
            raise UivnavError(
                f"{last} was trained with another net ({saved.kind}, {saved.arch()}, input "
                f"{saved.input_size}); use another --out, or --restart to start over"
            )
        before = raw["train"].get("config", {})
        changed = [k for k in RESUME_KEYS if k in before and before[k] != getattr(cfg, k)]
        if changed:
            diff = ", ".join(f"{k} {before[k]!r} → {getattr(cfg, k)!r}" for k in changed)
            raise UivnavError(
                f"{last} belongs to another run ({diff}); use another --out, or --restart"
            )
        model.load_state_dict(raw["state_dict"])
        optim.load_state_dict(raw["optimizer"])
        sched.load_state_dict(raw["scheduler"])
        epoch = int(raw["epoch"])
        history = list(raw["train"].get("history", []))
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise UivnavError(f"cannot resume from {last} ({exc!r}); rerun with --restart") from None
    tqdm.write(f"resuming {net.kind} training from {last} after epoch {epoch}")
    return epoch, history


def _fmt(rec: dict) -> str:
    return ", ".join(
        f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
        for k, v in rec.items()
        if k != "epoch"
    )


# --- from a dataset folder -------------------------------------------------------------------


def split_by_site(sites: list[str], val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Frame indices of the training and validation splits; whole sites go to one side."""
    names = sorted(set(sites))
    if len(names) < 2:
        raise UivnavError(
            f"a held-out split by site needs frames from ≥ 2 sites, got {len(names)} ({names})"
        )
    rng = np.random.default_rng(seed)
    n_val = min(max(1, round(val_fraction * len(names))), len(names) - 1)
    val_sites = set(rng.permutation(names)[:n_val].tolist())
    train = [i for i, s in enumerate(sites) if s not in val_sites]
    val = [i for i, s in enumerate(sites) if s in val_sites]
    return train, val


def train(cfg: TrainConfig, callback: Callable[[int, dict], None] | None = None) -> TrainResult:
    """Train the ``cfg.task`` net on the dataset folder ``cfg.data`` (split by site)."""
    from uivnav.perception.dataset import FrameDataset

    if cfg.data is None:
        raise UivnavError("no dataset folder given (--data DIR)")
    full = FrameDataset(cfg.data, task=cfg.task, ooi=cfg.ooi)
    if cfg.max_frames is not None:
        full = full.subset(range(min(cfg.max_frames, len(full))))
    sites = full.sites()
    train_idx, val_idx = split_by_site(sites, cfg.val_fraction, cfg.seed)
    train_data = full.subset(train_idx).load(cfg.progress, "loading training frames")
    val_data = full.subset(val_idx).load(cfg.progress, "loading validation frames")
    h, w = train_data.rgb.shape[-2:]
    arch = {k: v for k, v in (("widths", cfg.widths), ("stem_stride", cfg.stem_stride)) if v}
    size = (int(h), int(w))
    net = preset(cfg.preset, cfg.task, input_size=size, max_depth_m=full.max_depth_m, **arch)
    if cfg.init:
        from uivnav.perception.finetune import init_weights

        net = init_weights(cfg.init, cfg.task)[0].config
        if net.input_size != size:
            raise UivnavError(
                f"{cfg.init} takes {net.input_size[1]}×{net.input_size[0]} px frames, "
                f"{cfg.data} has {size[1]}×{size[0]}"
            )
    oois = full.oois()
    info = {
        "data": str(cfg.data),
        "train_sites": sorted(set(train_data.sites)),
        "val_sites": sorted(set(val_data.sites)),
        "ooi_kinds": oois,
    }
    ooi = cfg.ooi or (oois[0] if len(oois) == 1 else None)
    result = fit(cfg, net, train_data, val_data, info, ooi, callback)
    if not is_main_process():  # rank 0 exports; under torchrun the others are done
        return result
    from uivnav.perception.onnx_io import export_checkpoint

    result.onnx = export_checkpoint(result.checkpoint)
    metrics_path = Path(cfg.out) / f"{cfg.task}_metrics.json"
    tmp = metrics_path.with_name(f".{metrics_path.name}.tmp")
    tmp.write_text(json.dumps({"metrics": result.metrics, "history": result.history}, indent=2))
    os.replace(tmp, metrics_path)
    return result
