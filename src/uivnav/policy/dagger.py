"""DAgger (Ross et al. 2011): fly the policy, let the expert label what it saw, retrain.

Round ``r`` (0..N) first *evaluates* the current policy π_r in closed loop on a fixed set of
held-out procedurally generated sites (the same sites every round, so rounds compare), then,
for r < N, *collects*: π_r flies new generated sites (new seeds each round; never benchmark
scenarios), the programmed expert labels every frame it visited (ground-truth depth and seg,
the vehicle's pitch), the frames and labels (source ``expert``) are appended to the dataset, and
π_r is fine-tuned on the aggregate into π_{r+1}. π_0 is the given checkpoint or behaviour
cloning on the dataset. The ``gt-ir`` controller (default, fast) feeds the policy ground-truth
IR; ``nets`` runs the perception nets as UIVNav does.

Every flight flies what ``uivnav`` flies (``memory``, ``shield``, on by default): the Navigator
with the survey memory, so the IR it records is the *seen* IR (OOI imaged earlier drawn grey),
and with the safety layer, which stops and turns in place before walls (``sonar`` mounts the
forward sonar for it). The expert labels each frame *during* the flight, with its own survey
memory dead-reckoned along what was flown (the policy's path), so it scores paths by *new* OOI
as the policy's IR shows them; it is the confined-water teacher of
:mod:`uivnav.label.expert` (it stops and turns in place near walls; the label is the turn).
The dataset stores, per frame, the IR the policy saw (``ir/``), the same pixels the Navigator
fed it, so training and flight draw the IR alike.

Outputs in ``out``: ``bc/`` (π_0 when trained here), ``round_NN/`` (each fine-tuning run),
``dagger.csv`` and ``dagger.json`` (one row per round: closed-loop OOI fraction, collisions,
path length, how the flights ended, frames on which the Navigator held course, frames added,
validation accuracy). A flight ends at its first collision, far beyond the site (``lost``) or
after ``steps`` periods (:func:`uivnav.sim.rollout.fly`), so ``eval_collisions`` counts flights
that ended in one.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from uivnav.errors import TORCH_SEED_MAX, UivnavError, require_seed
from uivnav.io.frames import WATER_FIELDS, append_frames, next_frame_id
from uivnav.io.labels import EXPERT_ANNOTATOR, append_labels, make_label
from uivnav.io.layout import (
    IR_STAMP,
    LABELS_FILE,
    frame_file_name,
    make_folders,
    read_ir_stamp,
    write_frame,
    write_ir_stamp,
)
from uivnav.parallel.tasks import RayConfig, connect, failure_report, run_all, run_tasks
from uivnav.perception.ir import segdepth
from uivnav.policy.controllers import NavigatorController, survey_memory
from uivnav.policy.model import load_checkpoint
from uivnav.policy.navigator import Navigator, shipped_models
from uivnav.policy.onnx_policy import PolicySession, export_onnx
from uivnav.policy.shield import Shield, ShieldConfig
from uivnav.policy.train import TrainConfig, train_policy

PROFILES = {
    "tiny": {"sites": 1, "eval_sites": 1, "steps": 6, "epochs": 1, "site_size_m": (12.0, 10.0)},
    "quick": {"sites": 4, "eval_sites": 4, "steps": 150, "epochs": 3, "site_size_m": (40.0, 30.0)},
    "paper": {"sites": 20, "eval_sites": 10, "steps": 400, "epochs": 10, "site_size_m": (40, 30)},
}
CONTROLLERS = ("gt-ir", "nets")
KEEP = ("best", "last")
EVAL_STREAM, COLLECT_STREAM = 1, 2  # seed streams: default_rng([seed, stream, round, site])


@dataclass
class DaggerConfig:
    """``uivnav dagger``. None fields take the profile's value."""

    dataset: str  # dataset folder (appended to)
    out: str = "runs/dagger"  # output folder
    rounds: int = 3  # DAgger rounds
    profile: str = "quick"  # tiny | quick | paper
    policy: str | None = None  # start policy .pt (default: train behaviour cloning first)
    sites: int | None = None  # collection sites per round (default: the profile's)
    tanks: int = 0  # walled test tanks flown each round besides the ``sites`` reefs
    eval_sites: int | None = None  # held-out evaluation sites (default: the profile's)
    steps: int | None = None  # control steps per flight (default: the profile's)
    epochs: int | None = None  # fine-tuning epochs per round (default: the profile's)
    # generated site size W,H, m (default: the profile's)
    site_size_m: tuple[float, float] | None = None
    controller: str = "gt-ir"  # gt-ir: ground-truth IR (fast); nets: the perception nets (UIVNav)
    depth_model: str | None = None  # with --controller nets (default: the shipped models)
    seg_model: str | None = None  # with --controller nets (default: the shipped models)
    # the safety layer's depth net with --controller nets and the given nets (none: the shield
    # reads the IR's depth); the shipped models bring their own
    obstacle_depth_model: str | None = None
    ooi: str = "oyster"  # OOI kind: oyster | rock
    seed: int = 0  # site, flight and training seed
    train: dict = field(default_factory=dict)  # extra TrainConfig fields (batch_size, lr, ...)
    command: str = ""
    progress: bool = True  # progress bar on stderr
    ray: RayConfig | None = None  # fly each rollout as a Ray task there (docs/scale-out.md)
    memory: bool = True  # fly with the survey memory (the seen IR); the expert labels new OOI
    shield: bool = True  # fly with the safety layer, as ``uivnav`` does
    sonar: bool = False  # mount the forward sonar (uivnav.sim.sonar) for the safety layer
    workers: int = 1  # flights at once in worker processes (one thread each; same results)
    # which round's policy DAgger returns: best (the highest held-out OOI fraction among the
    # rounds without a collision, the later on a tie: Ross et al. return the best on held-out
    # data) | last
    keep: str = "best"

    def __post_init__(self) -> None:
        for name in ("memory", "shield", "sonar", "progress"):
            if not isinstance(getattr(self, name), bool):
                raise UivnavError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("rounds", "tanks", "seed", "workers"):
            if isinstance(getattr(self, name), bool) or not isinstance(getattr(self, name), int):
                raise UivnavError(f"{name} must be an integer, got {getattr(self, name)!r}")
        require_seed(self.seed, top=TORCH_SEED_MAX)
        if self.profile not in PROFILES:
            raise UivnavError(f"unknown profile {self.profile!r}; choose from {tuple(PROFILES)}")
        for key, value in PROFILES[self.profile].items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        if self.site_size_m is not None:
            size = tuple(self.site_size_m)
            if len(size) != 2 or not all(
                isinstance(v, (int, float)) and math.isfinite(v) and 8 <= v <= 400 for v in size
            ):
                raise UivnavError(f"site_size_m must be two sides of 8..400 m, got {size!r}")
            self.site_size_m = (float(size[0]), float(size[1]))
        for name in ("sites", "eval_sites", "steps", "epochs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise UivnavError(f"{name} must be an integer, got {value!r}")
        if not 1 <= self.workers <= 64:
            raise UivnavError(f"workers must be in 1..64, got {self.workers}")
        if not 1 <= self.rounds <= 100:
            raise UivnavError(f"rounds must be in 1..100, got {self.rounds}")
        for name in ("sites", "eval_sites", "steps", "epochs"):
            if not 1 <= getattr(self, name) <= 100000:
                raise UivnavError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        if not 0 <= self.tanks <= 100000:
            raise UivnavError(f"tanks must be ≥ 0, got {self.tanks}")
        if self.keep not in KEEP:
            raise UivnavError(f"keep must be one of {KEEP}, got {self.keep!r}")
        if self.controller not in CONTROLLERS:
            raise UivnavError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if (self.depth_model is None) != (self.seg_model is None):
            raise UivnavError("give both --depth-model and --seg-model (or neither)")
        if self.obstacle_depth_model is not None and self.depth_model is None:
            raise UivnavError("--obstacle-depth-model goes with --depth-model and --seg-model")
        if self.policy is not None and Path(self.policy).suffix != ".pt":
            raise UivnavError(f"DAgger fine-tunes a .pt policy checkpoint, got {self.policy!r}")
        fixed = {"dataset", "out", "profile", "init", "resume", "epochs", "command", "progress"}
        bad = set(self.train) - (set(TrainConfig.__dataclass_fields__) - fixed)
        if bad:
            raise UivnavError(f"train options {sorted(bad)} cannot be set for DAgger")


@dataclass
class DaggerResult:
    """Every round's row (``kept``: the round returned) and the kept round's policy."""

    rows: list[dict]
    policy_path: Path


def kept_round(rows: list[dict], keep: str) -> int:
    """The round ``keep`` returns: the last, or the best held-out flight without a collision
    (the later on a tie; the last when every round collided)."""
    if keep == "last":
        return len(rows) - 1
    safe = [i for i, r in enumerate(rows) if r["eval_collisions"] == 0] or [len(rows) - 1]
    return max(safe, key=lambda i: (rows[i]["eval_ooi_fraction"], i))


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
        self.flown_irs: list = []  # the IR the policy saw at each step of the last flight
        self.perception = None
        if cfg.controller == "nets":
            if cfg.depth_model:
                self.perception = Perception.load(
                    cfg.depth_model, cfg.seg_model, threads=1,
                    obstacle_depth=cfg.obstacle_depth_model,
                )  # fmt: skip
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

    def controller(self, session: PolicySession, camera, vehicle) -> NavigatorController:
        """What ``uivnav`` flies (``uivnav-gt-ir`` with ``gt-ir``): the Navigator with the
        survey memory and the safety layer when the config asks for them."""
        if self.perception is None:
            ctrl = NavigatorController.ground_truth_ir(session)
        else:
            ctrl = NavigatorController(Navigator(self.perception, session))
        nav = ctrl.navigator
        if self.cfg.memory:
            nav.memory = survey_memory(camera, vehicle)
        if self.cfg.shield:
            nav.shield = Shield(ShieldConfig(camera=camera), vehicle)
        nav.reset()
        return ctrl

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
        nav = self.controller(session, camera, vehicle)
        controller = _Labelling(nav, camera, self.cfg.memory) if record else nav
        sonar = None
        if self.cfg.sonar:
            from uivnav.sim.sonar import SonarConfig

            sonar = SonarConfig()
        run = fly(
            site, controller, camera=camera, vehicle=vehicle, renderer=renderer,
            seed=site_seed, record_frames=record, max_steps=self.cfg.steps, sonar=sonar,
        )  # fmt: skip
        self.held_frames += nav.navigator.bad_frames
        labels = controller.labels if record else []
        self.flown_irs = controller.irs if record else []
        return run, site, site_seed, water, camera, vehicle, labels


class _Labelling:
    """A DAgger flight: the Navigator flies, and the expert labels every frame as it comes
    (see the module docstring). ``irs[j]``: the IR the policy saw at step ``j`` (None on a
    frame it held course on); ``labels[j]``: the expert's action there."""

    needs_frames = True

    def __init__(self, nav: NavigatorController, camera, memory: bool) -> None:
        from uivnav.label.expert import ExpertController

        self.nav, self.name = nav, nav.name
        self.teacher = ExpertController(camera=camera, memory=memory)
        self.irs: list[np.ndarray | None] = []
        self.labels: list = []

    @property
    def shield_interventions(self) -> int | None:
        return self.nav.shield_interventions

    def reset(self, prior, start, vehicle, rng) -> None:
        self.nav.reset(prior, start, vehicle, rng)
        self.teacher.reset(prior, start, vehicle, rng)
        self.irs, self.labels = [], []

    def act(self, obs):
        action = self.nav.act(obs)
        ir = self.nav.navigator.last_ir
        self.irs.append(None if ir is None else ir.copy())
        self.labels.append(self.teacher.label(obs).action)
        self.teacher.flown(action)  # its memory follows the policy's path
        return action

    def done(self) -> bool:
        return False


def append_run(
    root: Path, run, site, site_seed, water, camera, vehicle, actions, irs: list | None
) -> int:
    """Append a run's frames and the expert's labels of them (``actions[j]``: frame ``j``'s,
    made during the flight) to the dataset.

    ``irs[j]`` is stored in ``ir/``: the IR the policy saw when it flew (the trained nets'
    with ``--controller nets``, the seen IR with the memory); None stores none (the frame's IR
    is then built from its depth and seg, as for the rest of a dataset without ``ir/``).
    """
    from uivnav.sim.vehicle import Pose, altitude

    make_folders(root, ("rgb", "depth", "seg") + (() if irs is None else ("ir",)))
    if len(actions) != len(run.frames) or (irs is not None and len(irs) != len(run.frames)):
        raise UivnavError(
            f"run {run.site}: {len(run.frames)} frames but {len(actions)} labels"
            + ("" if irs is None else f" and {len(irs)} IR images")
        )
    next_id = next_frame_id(root)
    rows, labels = [], []
    for j, frame in enumerate(run.frames):
        pose = Pose(*run.poses[j])
        action = actions[j]
        fid = str(next_id)  # as `uivnav dataset` writes it; files are zero-padded
        ir = None if irs is None else irs[j]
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
        if irs is not None:
            _stamp_flown_ir(root / "ir", [r["frame_id"] for r in rows])
    return len(rows)


def _stamp_flown_ir(folder: Path, new_ids: list[str]) -> None:
    """Stamp ``ir/`` as the as-flown IR of the frames it holds (a partial stamp: the
    dataset's other frames get the IR of their depth and seg), the new ones added."""
    stamp = read_ir_stamp(folder) if (folder / IR_STAMP).is_file() else {}
    # a full stamp or none (a folder from before stamps): every image in it is held
    held = stamp.get("frame_names") or sorted(p.name for p in folder.glob("*.png"))
    names = list(dict.fromkeys([*held, *(frame_file_name(f) for f in new_ids)]))
    made_by = {"source": "dagger: the IR each frame was flown on"}
    write_ir_stamp(folder, [n.removesuffix(".png") for n in names], made_by, partial=True)


_worker: dict = {}  # a worker process's _Flyer and policy session, reused across its flights


def _flight(job: tuple) -> tuple:
    """One flight of a DAgger round (a task: in this process or a Ray worker): ``(run, site,
    site_seed, water, camera, vehicle, labels, irs, held_frames)``; ``labels`` holds the
    expert's action for each recorded frame, ``irs`` the IR the policy saw of it when
    ``with_ir`` (the dataset keeps an ``ir/`` folder) or the IR is the seen one (``memory``):
    the Navigator's own, or on a frame it held course on Algorithm 1 of the frame."""
    cfg, policy_onnx, stream, rnd, i, with_ir = job
    key = (json.dumps(asdict(cfg), default=str), str(policy_onnx), policy_onnx.stat().st_mtime)
    if _worker.get("key") != key:
        flyer = _worker["flyer"] if _worker.get("cfg") == key[0] else _Flyer(cfg)
        _worker.update(key=key, cfg=key[0], flyer=flyer, session=PolicySession(policy_onnx))
    flyer, session = _worker["flyer"], _worker["session"]
    flyer.held_frames = 0
    record = stream == COLLECT_STREAM  # evaluation flights keep no frames
    flown = flyer.fly(session, stream, rnd, i, record=record)
    irs = []
    if record and (with_ir or cfg.memory):
        irs = [
            flyer.ir_of(f, session.meta.ir) if ir is None else ir
            for f, ir in zip(flown[0].frames, flyer.flown_irs, strict=True)
        ]
    return (*flown, irs, flyer.held_frames)


def _single_threaded() -> None:
    """Worker initializer: one compute thread per worker process."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["NUMBA_NUM_THREADS"] = "1"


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
            workers=cfg.workers, initializer=_single_threaded, desc=f"round {rnd}: evaluate",
            unit="flight", progress=cfg.progress,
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
                workers=cfg.workers, initializer=_single_threaded, ordered=True,
                desc=f"round {rnd}: collect", unit="flight", progress=cfg.progress,
            ):  # fmt: skip
                if not outcome.ok:
                    failed.append(outcome)
                    continue
                *flown, irs, _ = outcome.value
                added += append_run(root, *flown, irs if (with_ir or cfg.memory) else None)
            _report(failed, len(jobs), none_left=False)
            row["frames_added"] = added
            policy_pt = train(out / f"round_{rnd + 1:02d}", policy_pt, cfg.epochs)
        rows.append(row)
        _write_table(out, rows, cfg)
    kept = kept_round(rows, cfg.keep)
    for i, row in enumerate(rows):
        row["kept"] = i == kept
    _write_table(out, rows, cfg)
    return DaggerResult(rows, Path(rows[kept]["policy"]))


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
        + ("  kept" if row.get("kept") else "")
    )


def format_table(rows: list[dict]) -> str:
    return "\n".join(format_row(r) for r in rows)
