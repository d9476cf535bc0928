"""``uivnav reproduce``: the whole paper pipeline, stage by stage, resumable.

Stages, in the data flow's order (each in its own folder under ``--out``):

1. ``data_oyster``, ``data_rock`` — perception datasets rendered on procedurally generated
   sites (never the benchmark scenarios).
2. ``depth`` — the U-Net depth net (berHu), trained on the oyster data.
   ``data_obstacle`` and ``obstacle_depth``: the obstacle depth net the safety layer reads,
   trained (log-berHu) on the same sites with a share of frames posed by obstacles.
3. ``seg_oyster``, ``seg_rock`` — one segmentation net per OOI kind (Jaccard). The rock net is
   the only thing retrained for the domain-invariance experiment.
4. ``policy_data`` — survey frames on other generated oyster sites (with ``tanks``, walled
   test tanks too); their IR is built by the *trained* nets (what the policy sees in closed
   loop) and the expert labels them from the simulator's ground truth.
5. ``bc`` — behaviour cloning of the policy on that IR (from scratch, or with ``policy_init``
   fine-tuning a given policy, e.g. the shipped one, at ``FINE_TUNE_LR``).
6. ``dagger`` — DAgger rounds: the policy flies generated sites (and tanks) with the trained
   nets, the survey memory and the safety layer (as ``uivnav`` flies; the recorded IR is the
   seen IR), the confined-water expert labels what it saw by new OOI, the policy is retrained.
7. ``models`` — the ONNX models and ``manifest.json`` (the layout shipped in ``uivnav/models``).
8. ``benchmark`` — every method on every scenario, with those models.

A stage is skipped when its stamp matches its parameters and upstream stamps
(:mod:`uivnav.evaluate.stages`); a killed run resumes at the stage it was in, and training
stages resume from their last epoch checkpoint.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path

from uivnav.errors import UivnavError, require_seed
from uivnav.evaluate.stages import Stage, run_stages
from uivnav.files import atomic_folder, write_text
from uivnav.parallel.cpu import native_bf16
from uivnav.parallel.tasks import RayConfig, connect

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
NETS = ("depth.onnx", "seg_oyster.onnx", "seg_rock.onnx")  # a models folder's perception nets
OBSTACLE_NET = "obstacle_depth.onnx"  # the safety layer's depth net (optional in a models folder)
PERCEPTION_STAGES = (
    "data_oyster", "data_rock", "data_obstacle", "depth", "obstacle_depth", "seg_oyster",
    "seg_rock",
)  # fmt: skip
# the obstacle depth net's loss: log depth, so that an error counts relative to the range (a
# pillar 0.5 m away read at 2 m costs more than the seabed 15 m away read at 16.5 m)
OBSTACLE_RECIPE = {"depth_loss": "log-berhu", "obstacle_weight": 2.0, "augment": False}
FINE_TUNE_LR = 3e-4  # the policy's learning rate with policy_init (from scratch: 1e-3)
REPRODUCE_SEED_MAX = 2**31 - 1  # its stages seed torch with seed + 1000 … seed + 4000
# manifest data_sizes and validation
PERCEPTION_SIZES = ("depth_and_seg_oyster_frames", "seg_rock_frames", "obstacle_depth_frames")
PERCEPTION_FIGURES = ("depth", "seg_oyster", "seg_rock", "obstacle_depth")


@dataclass(frozen=True)
class Profile:
    """Sizes of one reproduction. ``quick`` fits 2 CPU cores; ``paper`` is the paper's sizes."""

    width: int = 160
    height: int = 120
    perception_sites: int = 24
    perception_tanks: int = 0  # walled test tanks in the oyster perception data, after the sites
    perception_near_share: float = 0.0  # share of those frames posed near an obstacle
    perception_frames: int = 50  # per site
    rock_sites: int = 24
    perception_preset: str = "quick"
    perception_epochs: int = 12
    # the perception recipe: the shipped nets' by default; ``quick_dr`` is issue #23's
    # (domain-randomized data, lower altitudes too); --augment and the gradient-matching depth
    # loss are fields here too (docs/perception/README.md has what each measured)
    perception_randomize: bool = False
    perception_altitude_m: tuple[float, float] = (2.0, 8.0)
    perception_augment: bool = False
    perception_depth_loss: str = "berhu"
    perception_obstacle_weight: float = 1.0  # depth loss weight of obstacle pixels
    # the obstacle depth net (docs/perception/README.md): the oyster data's sites with a share
    # of frames posed by an obstacle, facing it or beside the vehicle, and a loss on log depth
    obstacle_near_share: float = 0.3
    obstacle_near_heading_sd_deg: float = 45.0
    obstacle_epochs: int = 24
    policy_sites: int = 60
    policy_tanks: int = 12  # walled test tanks in the policy data with --tanks, besides the reefs
    policy_frames: int = 80  # per site
    policy_profile: str = "quick"
    policy_epochs: int = 12
    dagger_rounds: int = 2
    dagger_profile: str = "quick"
    dagger_sites: int = 8
    dagger_tanks: int = 2  # per round with --tanks, besides the reef sites
    dagger_epochs: int = 4
    dagger_sonar: bool = False  # DAgger flights mount the forward sonar for the safety layer
    dagger_keep: str = "best"  # the round shipped: best (held-out check) | last
    benchmark_seeds: int = 3
    benchmark_scenarios: tuple[str, ...] = ()  # () = all six
    benchmark_budget_m: float | None = None  # None = the per-site defaults


PROFILES = {
    "tiny": Profile(
        width=64,
        height=48,
        perception_sites=2,
        perception_tanks=1,
        perception_frames=6,
        rock_sites=2,
        perception_preset="tiny",
        perception_obstacle_weight=2.0,
        perception_epochs=1,
        obstacle_epochs=1,
        policy_sites=2,
        policy_tanks=1,
        policy_frames=8,
        policy_profile="tiny",
        policy_epochs=1,
        dagger_rounds=1,
        dagger_profile="tiny",
        dagger_sites=1,
        dagger_tanks=1,
        dagger_epochs=1,
        benchmark_seeds=1,
        benchmark_scenarios=("e_shape", "rock_reef"),
        benchmark_budget_m=12.0,
    ),  # fmt: skip
    # the shipped oyster nets' recipe: walled tanks in view, obstacle pixels counted twice in
    # the depth loss (docs/perception/README.md, near range)
    "quick": Profile(perception_tanks=16, perception_obstacle_weight=2.0),
    "quick_dr": Profile(  # issue #23's best measured recipe: DR data, no aug, plain berHu
        perception_randomize=True,
        perception_altitude_m=(1.2, 8.0),
    ),
    "paper": Profile(
        perception_sites=40,
        perception_frames=50,
        rock_sites=40,
        perception_preset="paper",
        perception_epochs=100,
        policy_sites=100,
        policy_tanks=20,
        policy_frames=200,
        policy_profile="paper",
        policy_epochs=100,
        dagger_rounds=3,
        dagger_profile="paper",
        dagger_sites=20,
        dagger_tanks=5,
        dagger_epochs=10,
        benchmark_seeds=5,
    ),  # fmt: skip
}


@dataclass
class ReproduceConfig:
    """``uivnav reproduce --profile tiny|quick|quick_dr|paper --out DIR [--device cpu|cuda]
    [--ship]``."""

    out: str = "runs/reproduce"  # output folder
    profile: str = "quick"  # tiny | quick | quick_dr | paper
    device: str = "cpu"  # cpu | cuda
    seed: int = 0  # seed of every stage
    threads: int | None = None  # torch threads (None: torch's default)
    # bfloat16 autocast for CPU training (default: on where the CPU computes it natively;
    # emulated it trains slower than float32)
    bf16: bool = field(default_factory=native_bf16)
    ship: bool = False  # copy the models into the package
    tanks: bool = False  # also train the policy in walled tanks (made wall collisions more common)
    models_dir: str = str(MODELS_DIR)  # where --ship copies the models
    # a models folder (e.g. the shipped src/uivnav/models) whose perception nets to keep: the
    # perception stages are skipped and only the policy is trained, on those nets' IR
    perception_from: str | None = None
    # a policy to fine-tune (a .pt checkpoint or an .onnx export, e.g. the shipped
    # src/uivnav/models/policy.onnx) instead of training one from scratch; BC and DAgger then
    # train at lr 3e-4 (FINE_TUNE_LR)
    policy_init: str | None = None
    progress: bool = True  # progress bar on stderr
    command: str = ""
    ray: RayConfig | None = None  # datasets, DAgger and benchmark as Ray tasks (same results)
    sizes: Profile = field(init=False)

    def __post_init__(self) -> None:
        require_seed(self.seed, top=REPRODUCE_SEED_MAX)
        if self.profile not in PROFILES:
            raise UivnavError(f"unknown profile {self.profile!r}; choose from {tuple(PROFILES)}")
        if self.device not in ("cpu", "cuda"):
            raise UivnavError(f"device must be 'cpu' or 'cuda', got {self.device!r}")
        self.sizes = PROFILES[self.profile]
        if self.perception_from is not None:
            folder = Path(self.perception_from)
            missing = [n for n in (*NETS, "manifest.json") if not (folder / n).is_file()]
            if missing:
                raise UivnavError(
                    f"perception_from {self.perception_from!r} is not a models folder "
                    f"(missing {', '.join(missing)})"
                )
            try:
                json.loads((folder / "manifest.json").read_text())
            except (OSError, UnicodeDecodeError, ValueError) as exc:
                raise UivnavError(
                    f"perception_from: cannot read {str(folder / 'manifest.json')!r} ({exc})"
                ) from None
        if self.policy_init is not None:
            init = Path(self.policy_init)
            if init.suffix not in (".pt", ".onnx") or not init.is_file():
                raise UivnavError(
                    f"policy_init {self.policy_init!r} is not a policy file (.pt or .onnx)"
                )


def _git_commit() -> str:
    """HEAD's commit, with ``+dirty`` when tracked files other than the shipped models differ
    from it (the models then come from code that no commit holds)."""

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], capture_output=True, text=True, check=True,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()  # fmt: skip

    try:
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ":(top)",
                    ":(exclude)../models")  # fmt: skip
        return git("rev-parse", "HEAD") + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _copy_dataset(src: Path, dst: Path) -> None:
    """A private copy of a dataset folder (DAgger appends to it)."""
    with atomic_folder(dst) as tmp:
        shutil.copytree(src, tmp, dirs_exist_ok=True)


def build_stages(cfg: ReproduceConfig) -> list[Stage]:
    """The pipeline's stages for ``cfg`` (see the module docstring)."""
    from uivnav.label.expert import ExpertConfig
    from uivnav.perception.dataset import DatasetConfig, make_dataset, write_ir
    from uivnav.perception.infer import Perception
    from uivnav.perception.memory import MemoryConfig
    from uivnav.perception.train import TrainConfig as PerceptionTrain
    from uivnav.perception.train import train as train_perception

    p, root = cfg.sizes, Path(cfg.out)
    net = partial(_net, root, cfg.perception_from)
    policy_tanks, dagger_tanks = (p.policy_tanks, p.dagger_tanks) if cfg.tanks else (0, 0)
    expert = ExpertConfig()  # the labeller; its settings are in the stamp, so new ones relabel
    memory = MemoryConfig()  # the memory DAgger flies and labels with: the same, for its stamp
    lr = {} if cfg.policy_init is None else {"lr": FINE_TUNE_LR}
    tuned = {} if cfg.policy_init is None else {"init": sha256(Path(cfg.policy_init)), **lr}
    size = {"width": p.width, "height": p.height}

    def dataset(
        ooi: str, sites: int, frames: int, seed: int, tanks: int = 0, near: float = 0.0,
        near_sd: float = DatasetConfig.near_heading_sd_deg,
    ):  # fmt: skip
        def run(folder: Path) -> dict:
            make_dataset(DatasetConfig(
                out=str(folder), sites=sites, tanks=tanks, frames=frames, ooi=ooi, seed=seed,
                progress=cfg.progress, ray=cfg.ray, randomize=p.perception_randomize,
                altitude_m=p.perception_altitude_m, near_share=near, near_heading_sd_deg=near_sd,
                **size,
            ))  # fmt: skip
            return {"frames": (sites + tanks) * frames, "sites": sites, "tanks": tanks}

        return run

    def perception(task: str, data: str, ooi: str | None, **recipe):
        def run(folder: Path) -> dict:
            train = {
                "epochs": p.perception_epochs, "augment": p.perception_augment,
                "depth_loss": p.perception_depth_loss,
                "obstacle_weight": p.perception_obstacle_weight if task == "depth" else 1.0,
                **recipe,
            }  # fmt: skip
            result = train_perception(PerceptionTrain(
                task=task, data=str(root / data), out=str(folder), preset=p.perception_preset,
                ooi=ooi, seed=cfg.seed, device=cfg.device, threads=cfg.threads,
                bf16=cfg.bf16 and cfg.device == "cpu", progress=cfg.progress,
                command=cfg.command, **train,
            ))  # fmt: skip
            print(result.report())
            return {"onnx": str(Path(result.onnx).resolve()), "metrics": result.metrics}

        return run

    def policy_data(folder: Path) -> dict:
        from uivnav.label.expert import AutolabelConfig, autolabel

        make_dataset(DatasetConfig(
            out=str(folder), sites=p.policy_sites, tanks=policy_tanks, frames=p.policy_frames,
            ooi="oyster", seed=cfg.seed + 3000, progress=cfg.progress, ray=cfg.ray, **size,
        ))  # fmt: skip
        nets = Perception.load(net("depth"), net("seg_oyster"))
        write_ir(folder, nets, progress=cfg.progress)
        summary = autolabel(
            AutolabelConfig(dataset=str(folder), expert=expert, progress=cfg.progress)
        )
        return {"frames": summary["frames"], "labelled": summary["labelled"]}

    def bc(folder: Path) -> dict:
        from uivnav.policy.train import TrainConfig, train_policy

        resume = (folder / "checkpoints").is_dir()
        result = train_policy(TrainConfig(
            dataset=str(root / "policy_data"), out=str(folder), profile=p.policy_profile,
            epochs=p.policy_epochs, device=cfg.device, seed=cfg.seed, command=cfg.command,
            threads=cfg.threads, bf16=cfg.bf16 and cfg.device == "cpu",
            progress=cfg.progress, resume=resume, init=None if resume else cfg.policy_init,
            **lr,
        ))  # fmt: skip
        return {"policy": str(Path(result.policy_path).resolve()), "metrics": result.metrics}

    def dagger(folder: Path) -> dict:
        from uivnav.policy.dagger import DaggerConfig, run_dagger

        # DAgger rounds cannot resume halfway (frames are appended): an interrupted DAgger
        # stage starts again from the behaviour-cloned policy and a fresh copy of the data
        data = folder / "dataset"
        for leftover in (data, folder / "runs"):
            shutil.rmtree(leftover, ignore_errors=True)
        _copy_dataset(root / "policy_data", data)
        bc_policy = json.loads((root / "bc" / "stage.json").read_text())["result"]["policy"]
        result = run_dagger(DaggerConfig(
            dataset=str(data), out=str(folder / "runs"), rounds=p.dagger_rounds,
            profile=p.dagger_profile, policy=bc_policy, sites=p.dagger_sites, tanks=dagger_tanks,
            epochs=p.dagger_epochs, sonar=p.dagger_sonar, controller="nets",
            depth_model=str(net("depth")), seg_model=str(net("seg_oyster")),
            obstacle_depth_model=_obstacle_net(root, cfg.perception_from), seed=cfg.seed + 4000,
            train={"device": cfg.device, "threads": cfg.threads,
                   "bf16": cfg.bf16 and cfg.device == "cpu", **lr},
            command=cfg.command, progress=cfg.progress, ray=cfg.ray, keep=p.dagger_keep,
        ))  # fmt: skip
        return {"policy": str(Path(result.policy_path).resolve()), "rounds": result.rows}

    def models(folder: Path) -> dict:
        return write_models(root, folder, cfg)

    def benchmark(folder: Path) -> dict:
        from uivnav.evaluate.benchmark import BenchmarkConfig, run_benchmark

        bench = BenchmarkConfig(
            scenarios=list(p.benchmark_scenarios) or None, seeds=p.benchmark_seeds,
            budget_m=p.benchmark_budget_m, out=str(folder / "results"),
            models_dir=str(root / "models"), camera_size=(p.width, p.height),
            progress=cfg.progress, command=cfg.command, ray=cfg.ray,
        )  # fmt: skip
        summary = run_benchmark(bench)
        return {"summary": str(folder / "results" / "summary.json"), "headline": summary}

    sized = asdict(p)
    recipe = asdict(Profile())  # the recipe's fields enter a stamp only when not the default,
    # so the stamps of runs made before they existed still match

    def changed(*keys: str) -> dict:
        return {k: sized[k] for k in keys if sized[k] != recipe[k]}

    perc = {k: sized[k] for k in ("width", "height", "perception_preset", "perception_epochs")}
    perc.update(changed("perception_augment", "perception_depth_loss"))
    drawn = changed("perception_randomize", "perception_altitude_m")
    kept = cfg.perception_from is not None
    nets = {"nets": {n: sha256(Path(cfg.perception_from) / n) for n in NETS}} if kept else {}
    # a kept folder's obstacle net enters only the stages that use it (DAgger's flights, models)
    obstacle = _obstacle_net(root, cfg.perception_from) if kept else None
    flown = {"obstacle_depth": sha256(Path(obstacle))} if obstacle is not None else {}
    stages = [
        Stage("data_oyster", dataset("oyster", p.perception_sites, p.perception_frames,
                                     cfg.seed + 1000, p.perception_tanks,
                                     p.perception_near_share),
              {**size, "sites": p.perception_sites, "frames": p.perception_frames,
               "seed": cfg.seed, **drawn,
               **changed("perception_tanks", "perception_near_share")}),
        Stage("data_obstacle", dataset("oyster", p.perception_sites, p.perception_frames,
                                       cfg.seed + 1000, p.perception_tanks,
                                       p.obstacle_near_share, p.obstacle_near_heading_sd_deg),
              {**size, "sites": p.perception_sites, "frames": p.perception_frames,
               "seed": cfg.seed, "tanks": p.perception_tanks, **drawn,
               **{k: sized[k] for k in ("obstacle_near_share", "obstacle_near_heading_sd_deg")}}),
        Stage("data_rock", dataset("rock", p.rock_sites, p.perception_frames, cfg.seed + 2000),
              {**size, "sites": p.rock_sites, "frames": p.perception_frames, "seed": cfg.seed,
               **drawn}),
        Stage("depth", perception("depth", "data_oyster", None),
              {**perc, **changed("perception_obstacle_weight")}, ("data_oyster",)),
        Stage("obstacle_depth", perception("depth", "data_obstacle", None,
                                           **OBSTACLE_RECIPE, epochs=p.obstacle_epochs),
              {**size, "perception_preset": p.perception_preset, **OBSTACLE_RECIPE,
               "epochs": p.obstacle_epochs}, ("data_obstacle",)),
        Stage("seg_oyster", perception("seg", "data_oyster", "oyster"), perc, ("data_oyster",)),
        Stage("seg_rock", perception("seg", "data_rock", "rock"), perc, ("data_rock",)),
        Stage("policy_data", policy_data, {**size, "sites": p.policy_sites,
              "tanks": policy_tanks, "frames": p.policy_frames, "seed": cfg.seed,
              "expert": asdict(expert), **nets},
              () if kept else ("depth", "seg_oyster")),
        Stage("bc", bc, {"profile": p.policy_profile, "epochs": p.policy_epochs, **tuned},
              ("policy_data",)),
        Stage("dagger", dagger, {**{k: sized[k] for k in ("dagger_rounds", "dagger_profile",
              "dagger_sites", "dagger_epochs", "dagger_sonar", "dagger_keep")},
              "tanks": dagger_tanks,
              "memory": asdict(memory), "shield": True, **lr, **flown},
              ("bc",) if kept else ("bc", "obstacle_depth")),
        Stage("models", models, {**nets, **flown}, ("dagger",) if kept else
              ("depth", "obstacle_depth", "seg_oyster", "seg_rock", "dagger")),
        Stage("benchmark", benchmark, {k: sized[k] for k in ("benchmark_seeds",
              "benchmark_scenarios", "benchmark_budget_m")}, ("models",)),
    ]  # fmt: skip
    return [s for s in stages if not (kept and s.name in PERCEPTION_STAGES)]


def _onnx(root: Path, stage: str) -> Path:
    return Path(json.loads((root / stage / "stage.json").read_text())["result"]["onnx"])


def _net(root: Path, perception_from: str | None, stage: str) -> Path:
    """The ONNX file of perception stage ``stage``: trained under ``root``, or kept from the
    models folder ``perception_from``."""
    if perception_from is None:
        return _onnx(root, stage)
    return Path(perception_from) / f"{stage}.onnx"


def _obstacle_net(root: Path, perception_from: str | None) -> str | None:
    """The obstacle depth net the shield reads: trained under ``root``, or kept from the models
    folder ``perception_from`` (None when that folder has none)."""
    path = _net(root, perception_from, OBSTACLE_NET.removesuffix(".onnx"))
    return str(path) if perception_from is None or path.is_file() else None


def write_models(root: Path, folder: Path, cfg: ReproduceConfig) -> dict:
    """Collect the final ONNX models into ``folder`` with a manifest (the shipped layout)."""
    from uivnav.policy.model import load_checkpoint
    from uivnav.policy.onnx_policy import export_onnx

    kept = cfg.perception_from is not None
    trained = ("policy_data", "bc", "dagger") if kept else (*PERCEPTION_STAGES, "policy_data",
                                                             "bc", "dagger")  # fmt: skip
    stamps = {s: json.loads((root / s / "stage.json").read_text()) for s in trained}
    policy_pt = Path(stamps["dagger"]["result"]["policy"])
    files = {n: _net(root, cfg.perception_from, n.removesuffix(".onnx")) for n in NETS}
    obstacle = _obstacle_net(root, cfg.perception_from)
    if obstacle is not None:  # a kept folder may have none: the shield then reads the IR's depth
        files[OBSTACLE_NET] = Path(obstacle)
    for name, src in files.items():
        shutil.copyfile(src, folder / name)
    export_onnx(*load_checkpoint(policy_pt), folder / "policy.onnx")
    names = [*files, "policy.onnx"]
    if kept:  # the nets' own figures, from the manifest they came with
        source = json.loads((Path(cfg.perception_from) / "manifest.json").read_text())
        perception = {  # None where that manifest does not say
            "sizes": {k: source.get("data_sizes", {}).get(k) for k in PERCEPTION_SIZES},
            "validation": {k: source.get("validation", {}).get(k) for k in PERCEPTION_FIGURES},
        }
    else:
        data = ("data_oyster", "data_rock", "data_obstacle")
        frames = [stamps[k]["result"]["frames"] for k in data]
        perception = {
            "sizes": dict(zip(PERCEPTION_SIZES, frames, strict=True)),
            "validation": {k: stamps[k]["result"]["metrics"] for k in PERCEPTION_FIGURES},
        }
    shield = {"obstacle_depth": OBSTACLE_NET} if OBSTACLE_NET in files else {}
    manifest = {
        "policy": "policy.onnx",
        "perception": {
            "oyster": {"depth": "depth.onnx", "seg": "seg_oyster.onnx", **shield},
            "rock": {"depth": "depth.onnx", "seg": "seg_rock.onnx", **shield},
        },
        "command": cfg.command,
        "profile": cfg.profile,
        "commit": _git_commit(),
        "data_sizes": {
            **perception["sizes"],
            "policy_labelled_frames": stamps["policy_data"]["result"]["labelled"],
            "dagger_rounds": stamps["dagger"]["result"]["rounds"],
        },
        "validation": {**perception["validation"], "policy_bc": stamps["bc"]["result"]["metrics"]},
        "sha256": {name: sha256(folder / name) for name in names},
    }
    if cfg.policy_init is not None:
        manifest["policy_init"] = {
            "file": str(Path(cfg.policy_init).resolve()), "sha256": sha256(Path(cfg.policy_init)),
            "lr": FINE_TUNE_LR,
        }  # fmt: skip
    if kept:  # where the nets were trained: a folder that kept its nets too names their origin
        manifest["perception_from"] = source.get("perception_from") or {
            "folder": str(Path(cfg.perception_from).resolve()),
            **{k: source[k] for k in ("command", "profile", "commit") if k in source},
        }
    write_text(folder / "manifest.json", json.dumps(manifest, indent=2, default=str))
    return {"files": names}


def ship(models: Path, dest: Path) -> None:
    """Replace the package's shipped models with a reproduction's ``models`` folder."""
    with atomic_folder(dest, replace=True) as tmp:  # the package holds the old or the new set
        for f in models.iterdir():
            if f.suffix == ".onnx" or f.name == "manifest.json":
                shutil.copyfile(f, tmp / f.name)


def reproduce(cfg: ReproduceConfig) -> dict:
    """Run every stage (skipping current ones), write ``report.md``, optionally ship."""
    if cfg.ray is not None:
        connect(cfg.ray)  # a bad address or a missing Ray fails before anything is written
    root = Path(cfg.out)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UivnavError(f"cannot create output folder {str(root)!r} ({exc.strerror})") from None
    cfg = replace(cfg, command=cfg.command or " ".join(["uivnav", *sys.argv[1:]]))
    results = run_stages(build_stages(cfg), root)
    report = write_report(root, cfg, results)
    if cfg.ship:
        ship(root / "models", Path(cfg.models_dir))
    return {"report": str(report), "stages": list(results)}


def write_report(root: Path, cfg: ReproduceConfig, results: dict) -> Path:
    """``report.md``: per-stage figures and the benchmark report."""
    lines = [f"# UIVNav reproduction ({cfg.profile} profile)", "", f"Command: `{cfg.command}`", ""]
    if cfg.perception_from is not None:
        lines.append(f"- perception nets kept from `{cfg.perception_from}` (their figures: its "
                     "manifest, copied into `models/manifest.json`)")  # fmt: skip
    if cfg.policy_init is not None:
        lines.append(f"- policy fine-tuned from `{cfg.policy_init}` (lr {FINE_TUNE_LR:g})")
    for name in ("depth", "obstacle_depth", "seg_oyster", "seg_rock", "bc"):
        if name in PERCEPTION_FIGURES and cfg.perception_from is not None:
            continue
        metrics = results.get(name, {}).get("metrics", {})
        shown = {k: round(v, 3) for k, v in metrics.items() if isinstance(v, float)}
        lines.append(f"- **{name}** held-out: {shown}")
    rounds = results.get("dagger", {}).get("rounds", [])
    if rounds:
        lines += [
            "",
            "## DAgger",
            "",
            "Held-out closed-loop check of each round; the kept round's policy is shipped.",
            "",
            "| round | OOI fraction | collisions | path (m) | kept |",
            "|---|---|---|---|---|",
        ]
        for r in rounds:
            lines.append(
                f"| {r['round']} | {r['eval_ooi_fraction']:.3f} | {r['eval_collisions']} | "
                f"{r['eval_path_m']:.1f} | {'✓' if r.get('kept') else ''} |"
            )  # fmt: skip
    bench = root / "benchmark" / "results" / "report.md"
    if bench.is_file():
        lines += ["", bench.read_text()]
    return write_text(root / "report.md", "\n".join(lines) + "\n")
