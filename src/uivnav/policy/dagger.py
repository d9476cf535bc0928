"""DAgger (Ross et al. 2011): fly the policy, let the expert label what it saw, retrain.

Round ``r`` (0..N) first *evaluates* the current policy π_r in closed loop on a fixed set of
held-out procedurally generated sites (the same sites every round, so rounds compare), then,
for r < N, *collects*: π_r flies new generated sites (new seeds each round; never benchmark
scenarios), the programmed expert labels every frame it visited (ground-truth depth and seg,
the vehicle's pitch), the frames and labels (source ``expert``) are appended to the dataset, and
π_r is fine-tuned on the aggregate into π_{r+1}. π_0 is the given checkpoint or behaviour
cloning on the dataset. The ``gt-ir`` controller (default, fast) feeds the policy ground-truth
IR; ``nets`` runs the perception nets as UIVNav does.

Outputs in ``out``: ``bc/`` (π_0 when trained here), ``round_NN/`` (each fine-tuning run),
``dagger.csv`` and ``dagger.json`` (one row per round: closed-loop OOI fraction, collisions,
path length, how the flights ended, frames on which the Navigator held course, frames added,
validation accuracy). A flight ends at its first collision or on leaving the site
(:func:`uivnav.sim.rollout.fly`), so ``eval_collisions`` counts flights that ended in one.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from uivnav.errors import UivnavError
from uivnav.io.frames import WATER_FIELDS, append_frames, next_frame_id
from uivnav.io.labels import EXPERT_ANNOTATOR, append_labels, make_label
from uivnav.io.layout import LABELS_FILE, make_folders, write_frame
from uivnav.parallel.tasks import RayConfig, connect, failure_report, run_all, run_tasks
from uivnav.perception.ir import segdepth
from uivnav.policy.controllers import NavigatorController
from uivnav.policy.model import load_checkpoint
from uivnav.policy.navigator import Navigator, shipped_models
from uivnav.policy.onnx_policy import PolicySession, export_onnx
from uivnav.policy.train import TrainConfig, train_policy

PROFILES = {
    "tiny": {"sites": 1, "eval_sites": 1, "steps": 6, "epochs": 1, "site_size_m": (12.0, 10.0)},
    "quick": {"sites": 4, "eval_sites": 4, "steps": 150, "epochs": 3, "site_size_m": (40.0, 30.0)},
    "paper": {"sites": 20, "eval_sites": 10, "steps": 400, "epochs": 10, "site_size_m": (40, 30)},
}
CONTROLLERS = ("gt-ir", "nets")
EVAL_STREAM, COLLECT_STREAM = 1, 2  # seed streams: default_rng([seed, stream, round, site])


@dataclass
class DaggerConfig:
    """``uivnav dagger``. None fields take the profile's value."""

    dataset: str
    out: str = "runs/dagger"
    rounds: int = 3
    profile: str = "quick"
    policy: str | None = None
    sites: int | None = None
    tanks: int = 0  # walled test tanks flown each round besides the ``sites`` reefs
    eval_sites: int | None = None
    steps: int | None = None
    epochs: int | None = None
    site_size_m: tuple[float, float] | None = None
    controller: str = "gt-ir"
    depth_model: str | None = None
    seg_model: str | None = None
    ooi: str = "oyster"
    seed: int = 0
    train: dict = field(default_factory=dict)  # extra TrainConfig fields (batch_size, lr, ...)
    command: str = ""
    progress: bool = True
    ray: RayConfig | None = None  # fly each rollout as a Ray task there (docs/scale-out.md)

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise UivnavError(f"unknown profile {self.profile!r}; choose from {tuple(PROFILES)}")
        for key, value in PROFILES[self.profile].items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        if not 1 <= self.rounds <= 100:
            raise UivnavError(f"rounds must be in 1..100, got {self.rounds}")
        for name in ("sites", "eval_sites", "steps", "epochs"):
            if not 1 <= getattr(self, name) <= 100000:
                raise UivnavError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        if not 0 <= self.tanks <= 100000:
            raise UivnavError(f"tanks must be ≥ 0, got {self.tanks}")
        if self.controller not in CONTROLLERS:
            raise UivnavError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if (self.depth_model is None) != (self.seg_model is None):
            raise UivnavError("give both --depth-model and --seg-model (or neither)")
        if self.policy is not None and Path(self.policy).suffix != ".pt":
            raise UivnavError(f"DAgger fine-tunes a .pt policy checkpoint, got {self.policy!r}")
        fixed = {"dataset", "out", "profile", "init", "resume", "epochs", "command", "progress"}
        bad = set(self.train) - (set(TrainConfig.__dataclass_fields__) - fixed)
        if bad:
            raise UivnavError(f"train options {sorted(bad)} cannot be set for DAgger")


@dataclass
class DaggerResult:
    rows: list[dict]
    policy_path: Path


def _policy_onnx(policy_pt: Path) -> Path:
    onnx_path = policy_pt.with_suffix(".onnx")
    if not onnx_path.is_file() or onnx_path.stat().st_mtime < policy_pt.stat().st_mtime:
        model, meta = load_checkpoint(policy_pt)
        export_onnx(model, meta, onnx_path)
    return onnx_path


class _Flyer:
    """Builds sites, renderers and controllers for one DAgger run."""

    def __init__(self, cfg: DaggerConfig) -> None:
        from uivnav.perception.infer import Perception

        self.cfg = cfg
        self.held_frames = 0  # frames the Navigator could not use (it held course)
        self.perception = None
        if cfg.controller == "nets":
            if cfg.depth_model:
                self.perception = Perception.load(cfg.depth_model, cfg.seg_model)
            else:
                self.perception = shipped_models(cfg.ooi)[1]

    def site(self, stream: int, rnd: int, i: int):
        """Site ``i`` of a round: a generated reef, or (collecting, past ``cfg.sites``) a tank."""
        from uivnav.sim.optics import random_water
        from uivnav.sim.scenarios import generate_site, generate_tank

        rng = np.random.default_rng([self.cfg.seed, stream, rnd, i])
        site_seed = int(rng.integers(1 << 31))
        kind = "eval" if stream == EVAL_STREAM else f"r{rnd:02d}"
        name = f"dagger_s{self.cfg.seed}_{kind}_{i:03d}"
        site_rng = np.random.default_rng(site_seed)
        if stream == COLLECT_STREAM and i >= self.cfg.sites:
            site = generate_tank(site_rng, self.cfg.ooi, name=name)
        else:
            site = generate_site(site_rng, self.cfg.ooi, self.cfg.site_size_m, name=name)
        return site, site_seed, random_water(rng)

    def ir_of(self, frame, ir_spec) -> np.ndarray:
        """The IR the policy sees for a frame: the trained nets' when it flies with them."""
        depth, seg = (frame.depth, frame.seg)
        if self.perception is not None:
            depth, seg = self.perception.predict(frame.rgb)
        return segdepth(depth, seg, ir_spec.max_depth_m, ir_spec.cmap)

    def controller(self, session: PolicySession) -> NavigatorController:
        if self.perception is None:
            return NavigatorController.ground_truth_ir(session)
        return NavigatorController(Navigator(self.perception, session))

    def fly(self, session: PolicySession, stream: int, rnd: int, i: int, record: bool):
        from uivnav.sim.camera import CameraConfig
        from uivnav.sim.render import Renderer
        from uivnav.sim.rollout import fly
        from uivnav.sim.vehicle import VehicleConfig

        h, w = session.input_size
        camera = CameraConfig(width=w, height=h)
        vehicle = VehicleConfig(actions=session.meta.actions)
        site, site_seed, water = self.site(stream, rnd, i)
        renderer = Renderer(site, camera, water=water, seed=site_seed)
        controller = self.controller(session)
        run = fly(
            site, controller, camera=camera, vehicle=vehicle, renderer=renderer,
            seed=site_seed, record_frames=record, max_steps=self.cfg.steps,
        )  # fmt: skip
        self.held_frames += controller.navigator.bad_frames
        return run, site, site_seed, water, camera, vehicle


def append_run(root: Path, run, site, site_seed, water, camera, vehicle, ir_of) -> int:
    """Label a run's frames with the expert and append frames + labels to the dataset.

    ``ir_of(frame)`` makes the IR stored in ``ir/``: the one the policy saw when it flew (the
    trained nets' with ``--controller nets``), the same kind the rest of ``ir/`` holds.
    """
    from uivnav.label.expert import Expert, ExpertConfig
    from uivnav.sim.vehicle import Pose, altitude

    make_folders(root)
    with_ir = (root / "ir").is_dir()
    expert_cfg = replace(
        ExpertConfig(), step_m=vehicle.step_length_m, target_altitude_m=site.start.altitude_m
    )
    expert = Expert(camera, expert_cfg, vehicle.actions)
    next_id = next_frame_id(root)
    rows, labels = [], []
    for j, frame in enumerate(run.frames):
        pose = Pose(*run.poses[j])
        action = expert.label(frame.depth, frame.seg, pose.pitch)
        fid = str(next_id)  # as `uivnav dataset` writes it; files are zero-padded
        ir = ir_of(frame) if with_ir else None
        write_frame(root, next_id, frame.rgb, frame.depth, frame.seg, ir)
        row = {
            "frame_id": fid, "world": site.name, "site_index": -1, "ooi": site.ooi,
            "site_seed": site_seed, "seed": run.seed, "x_m": pose.x, "y_m": pose.y,
            "z_m": pose.z, "heading_deg": math.degrees(pose.heading),
            "pitch_deg": math.degrees(pose.pitch), "altitude_m": altitude(site, pose),
            "water": water.name, "width": camera.width, "height": camera.height,
            "max_range_m": camera.max_range_m,
        }  # fmt: skip
        for f in WATER_FIELDS:
            for c, v in zip("rgb", getattr(water, f), strict=True):
                row[f"water_{f}_{c}"] = float(v)
        rows.append(row)
        labels.append(
            make_label(fid, action.yaw_class, action.pitch_class, "expert", EXPERT_ANNOTATOR)
        )
        next_id += 1
    if rows:
        append_frames(root, rows)
        append_labels(root / LABELS_FILE, labels)
    return len(rows)


_worker: dict = {}  # a worker process's _Flyer and policy session, reused across its flights


def _flight(job: tuple) -> tuple:
    """One flight of a DAgger round (a task: in this process or a Ray worker): ``(run, site,
    site_seed, water, camera, vehicle, irs, held_frames)``; ``irs`` holds the IR the policy saw
    of each recorded frame when ``with_ir`` (the dataset keeps an ``ir/`` folder)."""
    cfg, policy_onnx, stream, rnd, i, with_ir = job
    key = (json.dumps(asdict(cfg), default=str), str(policy_onnx), policy_onnx.stat().st_mtime)
    if _worker.get("key") != key:
        flyer = _worker["flyer"] if _worker.get("cfg") == key[0] else _Flyer(cfg)
        _worker.update(key=key, cfg=key[0], flyer=flyer, session=PolicySession(policy_onnx))
    flyer, session = _worker["flyer"], _worker["session"]
    flyer.held_frames = 0
    record = stream == COLLECT_STREAM  # evaluation flights keep no frames
    flown = flyer.fly(session, stream, rnd, i, record=record)
    irs = [flyer.ir_of(f, session.meta.ir) for f in flown[0].frames] if record and with_ir else []
    return (*flown, irs, flyer.held_frames)


def _report(failed: list, total: int, none_left: bool) -> None:
    """Name the flights that failed twice: an error when none is left, else a warning."""
    if not failed:
        return
    if none_left:
        raise UivnavError(failure_report(failed, total))
    tqdm.write(f"warning: {failure_report(failed, total)}", file=sys.stderr)


def run_dagger(cfg: DaggerConfig) -> DaggerResult:
    """Run the rounds (see the module docstring); returns the per-round table."""
    root, out = Path(cfg.dataset), Path(cfg.out)
    if not root.is_dir():
        raise UivnavError(f"dataset folder {str(root)!r} does not exist")
    if cfg.ray is not None:
        connect(cfg.ray)  # a bad address or a missing Ray fails before anything is written
    out.mkdir(parents=True, exist_ok=True)

    def train(run_dir: Path, init: Path | None, epochs: int | None) -> Path:
        tc = TrainConfig(
            dataset=str(root), out=str(run_dir), profile=cfg.profile, epochs=epochs,
            init=None if init is None else str(init), command=cfg.command,
            progress=cfg.progress, **cfg.train,
        )  # fmt: skip
        return train_policy(tc).policy_path

    policy_pt = Path(cfg.policy) if cfg.policy else train(out / "bc", None, None)
    with_ir = (root / "ir").is_dir()
    rows: list[dict] = []
    for rnd in range(cfg.rounds + 1):
        _, meta = load_checkpoint(policy_pt)
        row = {
            "round": rnd,
            "policy": str(policy_pt),
            "train_labels": meta.training.get("data", {}).get("train_frames"),
            "val_yaw_exact": meta.metrics.get("yaw_exact"),
            "val_pitch_exact": meta.metrics.get("pitch_exact"),
        }
        onnx = _policy_onnx(policy_pt)
        jobs = [(cfg, onnx, EVAL_STREAM, 0, i, False) for i in range(cfg.eval_sites)]
        flights, failed = run_all(
            _flight, jobs, [f"eval site {i}" for i in range(cfg.eval_sites)], ray=cfg.ray,
            desc=f"round {rnd}: evaluate", unit="flight", progress=cfg.progress,
        )  # fmt: skip
        _report(failed, len(jobs), none_left=not flights)
        runs = [f[0] for f in flights]
        row |= {
            "eval_ooi_fraction": float(np.mean([r.metrics["ooi_fraction"] for r in runs])),
            "eval_collisions": int(sum(r.metrics["collisions"] for r in runs)),
            "eval_path_m": float(np.mean([r.metrics["path_length_m"] for r in runs])),
            "eval_ooi_distance_m": float(np.mean([r.metrics["ooi_distance_m"] for r in runs])),
            "eval_endings": " ".join(
                f"{k}:{v}" for k, v in sorted(Counter(r.termination for r in runs).items())
            ),
            "eval_held_frames": sum(f[-1] for f in flights),
            "frames_added": 0,
        }
        if rnd < cfg.rounds:
            added, failed = 0, []
            collect = range(cfg.sites + cfg.tanks)
            jobs = [(cfg, onnx, COLLECT_STREAM, rnd, i, with_ir) for i in collect]
            for outcome in run_tasks(
                _flight, jobs, [f"round {rnd} site {i}" for i in collect], ray=cfg.ray,
                ordered=True, desc=f"round {rnd}: collect", unit="flight",
                progress=cfg.progress,
            ):  # fmt: skip
                if not outcome.ok:
                    failed.append(outcome)
                    continue
                *flown, irs, _ = outcome.value
                seen = iter(irs)  # the IR of each frame, in the order append_run asks for it
                added += append_run(root, *flown, lambda _frame, seen=seen: next(seen))
            _report(failed, len(jobs), none_left=False)
            row["frames_added"] = added
            policy_pt = train(out / f"round_{rnd + 1:02d}", policy_pt, cfg.epochs)
        rows.append(row)
        _write_table(out, rows, cfg)
    return DaggerResult(rows, policy_pt)


def _write_table(out: Path, rows: list[dict], cfg: DaggerConfig) -> None:
    tmp = out / "dagger.csv.tmp"
    pd.DataFrame(rows).to_csv(tmp, index=False)
    os.replace(tmp, out / "dagger.csv")
    tmp = out / "dagger.json.tmp"
    tmp.write_text(json.dumps({"config": asdict(cfg), "rounds": rows}, indent=2, default=str))
    os.replace(tmp, out / "dagger.json")


def format_row(row: dict) -> str:
    def f(v, spec):
        return "-" if v is None else format(v, spec)

    return (
        f"round {row['round']:>2}  ooi_fraction {row['eval_ooi_fraction']:.3f}  collisions "
        f"{row['eval_collisions']:>3}  path {row['eval_path_m']:7.1f} m  val yaw "
        f"{f(row['val_yaw_exact'], '.3f')} pitch {f(row['val_pitch_exact'], '.3f')}  "
        f"+{row['frames_added']} frames  ({row['eval_endings']})"
    )


def format_table(rows: list[dict]) -> str:
    return "\n".join(format_row(r) for r in rows)
