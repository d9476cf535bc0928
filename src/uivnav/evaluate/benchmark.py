"""The closed-loop benchmark: every method on every site for every seed, scored alike.

Each (site, method, seed) run flies through :func:`uivnav.sim.rollout.fly` (same vehicle,
limits, stopping rules and metrics for all) in a worker process. ``run_benchmark`` writes into
``out``:

* ``metrics.csv`` — one row a run (site, method, seed, the metrics, how the run ended);
* ``curves.csv`` — every run's coverage curve (site, method, seed, distance_m, ooi_imaged_share),
  one point a control step (at most 2 m apart);
* ``summary.json`` — per site and method the means (and standard deviations), and per method
  the mean over the oyster sites of its ``ooi_fraction`` (also ``ooi_distance_m`` and
  ``path_length_m``) relative to BCD's on the same site;
* ``report.md`` — the tables, the command that made them and the paper's numbers beside ours;
* ``trajectories_SITE.png`` (the paper's Fig. 4), ``trajectories.png`` (all sites),
  ``bars.png`` (the paper's Fig. 5) and ``coverage.png`` (imaged share against distance);
  ``runs/SITE__METHOD__sSEED.npz`` (poses, path, actions, surge, curve).

Everything is written to a temporary folder beside ``out`` and moved into place at the end, so
a folder that exists is complete. The temporary folder names its owner (host and process id)
while the run lasts; the next run removes those whose owner is gone (a killed run's).

The survey protocol (docs/design.md): every method flies one distance budget of ground track —
BCD's plan is cut at it, and ``bcd-full`` (BCD's whole plan) is a reference row beside it — and a
run ends on a collision, on the budget, when the controller is done, or ``lost`` (far beyond the
map; the world goes on as sand there). The default budget is :data:`BUDGET_DIAGONALS` times the
site's diagonal (144 m on the 60 m × 40 m reefs, 43 m in the pool). Every method flies every seed
(BCD's seed sets where its lane grid lies).

Methods come from :data:`METHODS`: a name maps to a :class:`MethodSpec` whose ``factory`` (a
callable or a lazily imported ``"module:function"``) builds a controller from a
:class:`MethodContext`. Stages that provide a controller (the expert, the Navigator) add an entry
here, pointing at their own code, so this module imports them only when that method is flown.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uivnav.actions import N_CLASSES
from uivnav.errors import UivnavError, require_budget
from uivnav.evaluate.protocol import BUDGET_DIAGONALS, PAPER
from uivnav.files import atomic_folder
from uivnav.parallel.tasks import RayConfig
from uivnav.sim.camera import CameraConfig
from uivnav.sim.vehicle import VehicleConfig
from uivnav.sim.world import OOI, SiteMap, load_site

GENERATED_SEED = 90000  # generated validation site k is generate_site(default_rng(90000 + k))
GENERATED_SIZES_M = ((60.0, 40.0), (40.0, 30.0))  # alternating: the scenarios' size, training's
TANK_SEED = 95000  # generated validation tank k is generate_tank(default_rng(95000 + k))
METRIC_COLUMNS = (
    "path_length_m",
    "ooi_distance_m",
    "ooi_fraction",
    "ooi_imaged_share",
    "site_coverage",
    "distance_to_50_m",
    "distance_to_80_m",
    "distance_to_90_m",
    "outside_m",
    "collisions",
    "steps",
    "shield_interventions",
    "pitch_extreme_share",
    "pitch_flip_share",
    "pitch_max_deg",
)
CURVE_COLUMNS = ("site", "method", "seed", "distance_m", "ooi_imaged_share")
CSV_COLUMNS = (
    "site",
    "method",
    "seed",
    *METRIC_COLUMNS,
    "termination",
    "budget_m",
    "ooi_area_share",
    "wall_s",
)


# --- the method registry ------------------------------------------------------------------------


@dataclass(frozen=True)
class MethodContext:
    """What a controller factory gets: the site (its operator's prior comes later, from the
    rollout), the camera and vehicle every method shares, the run's seed and the models folder."""

    site: SiteMap
    camera: CameraConfig
    vehicle: VehicleConfig
    seed: int
    models_dir: str | None = None


@dataclass(frozen=True)
class MethodSpec:
    """A benchmark method. ``factory(ctx) -> Controller`` is a callable or ``"module:name"``;
    ``check()`` (optional, same forms) returns None when the method can run, else why not."""

    name: str
    description: str
    factory: Callable | str
    uses_budget: bool = True  # False only for a reference row that flies its whole plan
    check: Callable | str | None = None
    in_default: bool = True  # flown when no --methods are given

    def resolve(self, what: Callable | str) -> Callable:
        if callable(what):
            return what
        module, _, attr = what.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise UivnavError(f"method {self.name!r} is not available ({what}: {exc})") from None

    def unavailable(self, models_dir: str | None = None) -> str | None:
        """None when the method can be flown, else the reason."""
        try:
            self.resolve(self.factory)
            if self.check is not None:
                return self.resolve(self.check)(models_dir)
        except UivnavError as exc:
            return str(exc)
        return None

    def build(self, ctx: MethodContext):
        return self.resolve(self.factory)(ctx)


def _bcd(ctx: MethodContext):
    from uivnav.baselines.bcd import BCDController

    return BCDController(camera=ctx.camera)


def _bb(ctx: MethodContext):
    from uivnav.baselines.brownian import BrownianBridgeController

    return BrownianBridgeController()


def _random(ctx: MethodContext):
    from uivnav.baselines.random_actions import RandomActions

    return RandomActions()


METHODS: dict[str, MethodSpec] = {}


def register_method(spec: MethodSpec) -> None:
    """Add (or replace) a method; workers see it when it is registered at import time."""
    METHODS[spec.name] = spec


register_method(
    MethodSpec(
        "bcd",
        "boustrophedon coverage lawnmower given the boundary and obstacles, cut at the budget",
        _bcd,
    )
)
register_method(
    MethodSpec(
        "bcd-full",
        "reference: BCD's whole plan, whatever its length (not held to the budget)",
        _bcd,
        uses_budget=False,
    )
)
register_method(MethodSpec("bb", "Brownian-bridge random walk between random waypoints", _bb))
register_method(
    MethodSpec(
        "random",
        "uniformly random yaw classes at level pitch (a lower bound)",
        _random,
        in_default=False,
    )
)
register_method(
    MethodSpec(
        "uivnav",
        "UIVNav as deploy flies it: trained nets → seen IR (survey memory) → trained policy",
        "uivnav.policy.controllers:uivnav_controller",
        check="uivnav.policy.controllers:check_shipped_models",
    )
)
register_method(
    MethodSpec(
        "uivnav-area",
        "uivnav given the survey area (the site's boundary, as BCD is; deploy --survey-box-m)",
        "uivnav.policy.controllers:area_controller",
        check="uivnav.policy.controllers:check_shipped_models",
        in_default=False,
    )
)
register_method(
    MethodSpec(
        "uivnav-paper",
        "ablation: the paper's method alone, trained nets → IR → trained policy, no memory",
        "uivnav.policy.controllers:paper_controller",
        check="uivnav.policy.controllers:check_shipped_models",
    )
)
register_method(
    MethodSpec(
        "uivnav-gt-ir",
        "ablation: ground-truth IR → trained policy",
        "uivnav.policy.controllers:gt_ir_controller",
        check="uivnav.policy.controllers:check_shipped_models",
    )
)
register_method(
    MethodSpec(
        "expert",
        "programmed expert on ground-truth depth + seg (a reference labeller, not UIVNav)",
        "uivnav.label.expert:expert_controller",
    )
)


def available_methods(models_dir: str | None = None) -> list[str]:
    """Names of the registered methods that can be flown now."""
    return [name for name, spec in METHODS.items() if spec.unavailable(models_dir) is None]


# --- configuration ------------------------------------------------------------------------------


@dataclass(frozen=True)
class BenchmarkConfig:
    """``uivnav benchmark``. No scenarios, worlds, generated sites or tanks: all six scenarios; no
    methods: every available one; ``budget_m`` None: :data:`BUDGET_DIAGONALS` × each site's
    diagonal. ``generated`` adds that many procedurally generated oyster sites
    (``generated_000``…, seeds from :data:`GENERATED_SEED`, never used for training): the sites
    to validate and tune on, where the benchmark scenarios must not be; ``tanks`` likewise adds
    generated walled test tanks (``tank_000``…, seeds from :data:`TANK_SEED`)."""

    # benchmark scenarios (default: all six unless --world, --generated or --tanks)
    scenarios: tuple[str, ...] | list[str] | None = None
    worlds: tuple[str, ...] | list[str] | None = None  # site-map YAML files
    # add N generated oyster validation sites (never training data: tune on these)
    generated: int = 0
    tanks: int = 0  # add N generated walled test tanks (validation sites, like --generated)
    # index of the first generated site and tank (12: tune on generated_012… and report on the
    # first twelve, so what is reported was not tuned on)
    first_site: int = 0
    methods: tuple[str, ...] | list[str] | None = None  # methods to fly (default: all available)
    seeds: int = 5  # seeds per site and method
    budget_m: float | None = None  # distance budget, m (default: 2 × each site's diagonal)
    out: str = "runs/benchmark"  # output folder (replaced when done)
    workers: int = 2  # worker processes
    # trained models of the learned methods (default: the shipped ones)
    models_dir: str | None = None
    camera_size: tuple[int, int] = (160, 120)  # camera image size W H, px
    usable_range_m: float = 10.0  # OOI counts as imaged when seen closer than this, m
    water: str | None = None  # water type of every site, e.g. coastal_7C (default: coastal_1C)
    sonar: bool = False  # mount the forward sonar (uivnav.sim.sonar) on every vehicle
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    progress: bool = True  # progress bar on stderr
    command: str | None = None
    ray: RayConfig | None = None  # run each (site, method, seed) as a Ray task there

    def __post_init__(self) -> None:
        for name in ("scenarios", "worlds", "methods"):
            value = getattr(self, name)
            object.__setattr__(self, name, tuple(value) if value else ())
        for name in ("generated", "tanks", "first_site"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 1000:
                raise UivnavError(f"{name} must be an integer in 0..1000, got {value!r}")
        if not isinstance(self.seeds, int) or not 1 <= self.seeds <= 1000:
            raise UivnavError(f"seeds must be an integer in 1..1000, got {self.seeds!r}")
        if self.budget_m is not None:
            require_budget(self.budget_m)
        if not isinstance(self.workers, int) or not 1 <= self.workers <= 64:
            raise UivnavError(f"workers must be an integer in 1..64, got {self.workers!r}")
        if not self.usable_range_m > 0:
            raise UivnavError(f"usable_range_m must be positive, got {self.usable_range_m!r}")
        CameraConfig(width=self.camera_size[0], height=self.camera_size[1])
        if self.water is not None:
            from uivnav.sim.optics import water_type

            water_type(self.water)

    @property
    def camera(self) -> CameraConfig:
        return CameraConfig(width=self.camera_size[0], height=self.camera_size[1])

    def command_line(self) -> str:
        """An equivalent ``uivnav benchmark`` command."""
        parts = ["uivnav", "benchmark"]
        if self.scenarios:
            parts += ["--scenario", *self.scenarios]
        if self.worlds:
            parts += ["--world", *self.worlds]
        if self.generated:
            parts += ["--generated", str(self.generated)]
        if self.tanks:
            parts += ["--tanks", str(self.tanks)]
        if self.first_site:
            parts += ["--first-site", str(self.first_site)]
        if self.methods:
            parts += ["--methods", ",".join(self.methods)]
        parts += ["--seeds", str(self.seeds)]
        if self.budget_m is not None:
            parts += ["--budget-m", f"{self.budget_m:g}"]
        if self.water is not None:
            parts += ["--water", self.water]
        if self.sonar:
            parts += ["--sonar"]
        drift = self.vehicle.drift
        for flag, value in (
            ("--current-mps", drift.current_mps),
            ("--speed-error", drift.speed_error),
            ("--heading-noise-deg", drift.heading_noise_deg),
        ):
            if value:
                parts += [flag, f"{value:g}"]
        parts += ["--out", self.out, "--workers", str(self.workers)]
        return " ".join(parts)


def default_budget_m(site: SiteMap) -> float:
    """The default distance budget: :data:`BUDGET_DIAGONALS` × the site's diagonal."""
    return BUDGET_DIAGONALS * math.hypot(site.width_m, site.height_m)


def _resolve_sites(cfg: BenchmarkConfig) -> list[tuple[SiteMap, bool]]:
    """The sites, each with whether it counts as an oyster site for the headline."""
    from uivnav.sim.scenarios import (
        OYSTER_SCENARIOS,
        SCENARIOS,
        generate_site,
        generate_tank,
        scenario,
    )

    sites = []
    chosen = cfg.scenarios or cfg.worlds or cfg.generated or cfg.tanks
    for name in cfg.scenarios if chosen else tuple(SCENARIOS):
        sites.append((scenario(name), name in OYSTER_SCENARIOS))
    for path in cfg.worlds:
        site = load_site(path)
        sites.append((site, site.ooi == "oyster"))
    for k in range(cfg.first_site, cfg.first_site + cfg.generated):
        size = GENERATED_SIZES_M[k % len(GENERATED_SIZES_M)]
        rng = np.random.default_rng(GENERATED_SEED + k)
        sites.append((generate_site(rng, size_m=size, name=f"generated_{k:03d}"), True))
    for k in range(cfg.first_site, cfg.first_site + cfg.tanks):
        tank = generate_tank(np.random.default_rng(TANK_SEED + k), name=f"tank_{k:03d}")
        sites.append((tank, False))  # not in the reef headline, as the pool is not
    seen: set[str] = set()
    for site, _ in sites:
        if site.name in seen:
            raise UivnavError(f"two sites are named {site.name!r}; give each world a unique name")
        seen.add(site.name)
    return sites


def _resolve_methods(cfg: BenchmarkConfig) -> list[MethodSpec]:
    available = available_methods(cfg.models_dir)
    names = cfg.methods or tuple(n for n in available if METHODS[n].in_default)
    specs = []
    for name in names:
        if name not in METHODS:
            raise UivnavError(
                f"unknown method {name!r}; available: {', '.join(available) or 'none'}"
            )
        reason = METHODS[name].unavailable(cfg.models_dir)
        if reason is not None:
            raise UivnavError(f"{reason}; available: {', '.join(available) or 'none'}")
        specs.append(METHODS[name])
    if len(set(names)) != len(names):
        raise UivnavError(f"methods listed twice: {', '.join(names)}")
    return specs


def _check_out(out: Path) -> None:
    """Refuse an ``out`` that is not a folder, or is not empty and holds no previous result."""
    if out.exists():
        if not out.is_dir():
            raise UivnavError(f"output folder {str(out)!r} exists and is not a folder")
        if any(out.iterdir()) and not (out / "summary.json").is_file():
            raise UivnavError(
                f"output folder {str(out)!r} is not empty and holds no benchmark results; "
                "choose another --out"
            )


OWNER_FILE = ".owner"  # in a benchmark's temporary folder: "HOST PID" of the run building it


def _remove_stale(out: Path) -> None:
    """Remove the temporary folders that killed runs left beside ``out`` (their owner file
    names a process of this host that is gone; other folders stay), and say so in one line."""
    import glob
    import shutil
    import sys

    removed = []
    for tmp in sorted(out.parent.glob(glob.escape(f".{out.name}.tmp-") + "*")):
        try:
            host, pid = (tmp / OWNER_FILE).read_text().split()
            gone = host == socket.gethostname() and int(pid) > 0 and not _alive(int(pid))
        except (OSError, ValueError):
            continue  # another kind's folder, or a run that is just starting
        if gone:
            shutil.rmtree(tmp, ignore_errors=True)
            removed.append(tmp.name)
    if removed:
        print(
            f"removed {len(removed)} folder(s) that killed benchmark runs left beside {out}: "
            f"{', '.join(removed)}",
            file=sys.stderr,
        )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


# --- running ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Task:
    site: SiteMap
    method: str
    seed: int
    budget_m: float | None
    camera: CameraConfig
    vehicle: VehicleConfig
    usable_range_m: float
    water: str | None
    models_dir: str | None
    sonar: bool = False


def _fly_one(task: _Task) -> dict:
    """Fly one run (in a worker): its csv row and its trajectory."""
    from uivnav.sim.rollout import fly
    from uivnav.sim.sonar import SonarConfig

    spec = METHODS[task.method]
    ctx = MethodContext(task.site, task.camera, task.vehicle, task.seed, task.models_dir)
    t0 = time.perf_counter()
    run = fly(
        task.site,
        spec.build(ctx),
        camera=task.camera,
        vehicle=task.vehicle,
        water=task.water,
        budget_m=task.budget_m,
        seed=task.seed,
        usable_range_m=task.usable_range_m,
        sonar=SonarConfig() if task.sonar else None,
    )
    row = {"site": task.site.name, "method": task.method, "seed": task.seed, **run.metrics}
    row.update(
        termination=run.termination,
        budget_m=task.budget_m if task.budget_m is not None else float("nan"),
        ooi_area_share=task.site.area_share(OOI),
        wall_s=time.perf_counter() - t0,
    )
    return {
        "row": row,
        "poses": run.poses.astype(np.float32),
        "path": run.path.astype(np.float32),
        "actions": run.actions.astype(np.int8),
        "surge": run.surge.astype(np.float32),
        "curve": run.curve.astype(np.float32),
    }


def _tasks(cfg: BenchmarkConfig, sites, specs) -> list[_Task]:
    tasks = []
    for site, _ in sites:
        budget = cfg.budget_m if cfg.budget_m is not None else default_budget_m(site)
        for spec in specs:
            for seed in range(cfg.seeds):
                tasks.append(
                    _Task(
                        site,
                        spec.name,
                        seed,
                        budget if spec.uses_budget else None,
                        cfg.camera,
                        cfg.vehicle,
                        cfg.usable_range_m,
                        cfg.water,
                        cfg.models_dir,
                        cfg.sonar,
                    )
                )
    return tasks


def _single_threaded() -> None:
    """Worker initializer: one compute thread per worker process."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["NUMBA_NUM_THREADS"] = "1"


def _run_all(
    tasks: list[_Task], workers: int, progress: bool, ray: RayConfig | None = None
) -> list[dict]:
    """Fly every task in worker processes (each renders single-threaded, so workers share the
    cores) or as Ray tasks; a run that fails twice is reported and left out, the others kept."""
    import sys

    from uivnav.parallel.tasks import failure_report, run_all

    names = [f"{t.site.name}/{t.method}/s{t.seed}" for t in tasks]
    results, failed = run_all(
        _fly_one, tasks, names, workers=workers, ray=ray, initializer=_single_threaded,
        desc="benchmark", unit="run", progress=progress,
    )  # fmt: skip
    if failed and not results:
        raise UivnavError(failure_report(failed, len(tasks)))
    if failed:
        print(f"warning: {failure_report(failed, len(tasks))}", file=sys.stderr)
    return results


def summarise(rows: list[dict], sites, specs, cfg: BenchmarkConfig) -> dict:
    """summary.json: per site and method mean/std, and the headline ratios against BCD."""
    summary = {"command": cfg.command or cfg.command_line(), "sites": {}, "headline": {}}
    summary["paper_uivnav"] = dict(PAPER)
    for site, oyster in sites:
        entry = {
            "ooi": site.ooi,
            "oyster_site": oyster,
            "ooi_area_share": site.area_share(OOI),
            "size_m": [site.width_m, site.height_m],
            "budget_m": cfg.budget_m if cfg.budget_m is not None else default_budget_m(site),
            "methods": {},
        }
        for spec in specs:
            mine = [r for r in rows if r["site"] == site.name and r["method"] == spec.name]
            stats = {"runs": len(mine), "flies_budget": spec.uses_budget}
            for col in METRIC_COLUMNS:
                values = np.array([np.nan if r[col] is None else r[col] for r in mine], float)
                stats.update(_mean_std(col, values))
            stats["terminations"] = {
                t: sum(r["termination"] == t for r in mine)
                for t in sorted({r["termination"] for r in mine})
            }
            entry["methods"][spec.name] = stats
        summary["sites"][site.name] = entry
    oyster_sites = [s.name for s, oyster in sites if oyster]
    if "bcd" in {s.name for s in specs} and oyster_sites:
        for spec in specs:
            ratios = {}
            for key, col in (
                ("ooi_fraction_vs_bcd", "ooi_fraction"),
                ("ooi_distance_vs_bcd", "ooi_distance_m"),
                ("path_length_vs_bcd", "path_length_m"),
            ):
                per_site = []
                for name in oyster_sites:
                    methods = summary["sites"][name]["methods"]
                    base, ours = methods["bcd"][col], methods[spec.name][col]
                    if base is not None and ours is not None and base > 0:
                        per_site.append(ours / base)
                ratios[key] = float(np.mean(per_site)) if per_site else None
            ratios["sites"] = oyster_sites
            summary["headline"][spec.name] = ratios
    return summary


def class_summary(results: list[dict], order: list[str]) -> dict:
    """Per method, the yaw and pitch classes flown: the share of control periods in each class
    over every run, the pitch-flip share over all consecutive periods (pooled from each run's
    ``pitch_flip_share``), the largest pitch, and how far each histogram is from the expert's
    (total variation, ½ Σ |p − q|, per site, then averaged over the sites both flew; None
    without an expert)."""

    def shares(acts: list[np.ndarray], axis: int) -> np.ndarray:
        flat = np.concatenate([a.reshape(-1, 2)[:, axis] for a in acts]).astype(np.int64)
        counts = np.bincount(flat, minlength=N_CLASSES)[:N_CLASSES].astype(float)
        return counts / max(counts.sum(), 1.0)

    flown: dict = {}
    for r in results:
        flown.setdefault(r["row"]["method"], {}).setdefault(r["row"]["site"], []).append(r)
    out = {}
    for name in (m for m in order if m in flown):
        rows = [r["row"] for site in flown[name].values() for r in site]
        acts = [r["actions"] for site in flown[name].values() for r in site]
        pitch = shares(acts, 1)
        pairs = sum(max(row["steps"] - 1, 0) for row in rows)
        flips = sum(round((row["pitch_flip_share"] or 0.0) * (row["steps"] - 1)) for row in rows)
        entry = {
            "periods": int(sum(row["steps"] for row in rows)),
            "yaw": shares(acts, 0).round(4).tolist(),
            "pitch": pitch.round(4).tolist(),
            "pitch_extreme_share": float(pitch[[0, N_CLASSES - 1]].sum()),
            "pitch_flip_share": flips / pairs if pairs else None,
            "pitch_max_deg": max(float(row["pitch_max_deg"]) for row in rows),
        }
        for axis, k in (("yaw", 0), ("pitch", 1)):
            tv = [
                0.5 * float(np.abs(
                    shares([r["actions"] for r in mine], k)
                    - shares([r["actions"] for r in flown["expert"][site]], k)
                ).sum())
                for site, mine in flown[name].items()
                if site in flown.get("expert", {})
            ]  # fmt: skip
            entry[f"{axis}_tv_to_expert"] = float(np.mean(tv)) if tv else None
        out[name] = entry
    return out


def _mean_std(col: str, values: np.ndarray) -> dict:
    """Mean and std of one metric over a method's runs on a site, over the runs where it is
    defined (NaN: a collided run's fraction, a share on a site without OOI, a share never
    reached); ``{col}_n`` counts those runs. None when no run defines it."""
    ok = values[np.isfinite(values)]
    if not ok.size:
        return {col: None, f"{col}_std": None, f"{col}_n": 0}
    return {col: float(ok.mean()), f"{col}_std": float(ok.std()), f"{col}_n": int(ok.size)}


def run_benchmark(cfg: BenchmarkConfig) -> dict:
    """Fly the benchmark and write its files into ``cfg.out``; returns the summary."""
    sites = _resolve_sites(cfg)
    specs = _resolve_methods(cfg)
    out = Path(cfg.out)
    _check_out(out)
    _remove_stale(out)
    with atomic_folder(out, replace=True) as tmp:
        owner = tmp / OWNER_FILE
        owner.write_text(f"{socket.gethostname()} {os.getpid()}")
        results = _run_all(_tasks(cfg, sites, specs), cfg.workers, cfg.progress, cfg.ray)
        order = {s.name: i for i, (s, _) in enumerate(sites)}
        rank = {s.name: i for i, s in enumerate(specs)}
        results.sort(
            key=lambda r: (order[r["row"]["site"]], rank[r["row"]["method"]], r["row"]["seed"])
        )
        rows = [r["row"] for r in results]
        summary = summarise(rows, sites, specs, cfg)
        summary["classes"] = class_summary(results, [s.name for s in specs])
        _write(tmp, results, rows, summary, sites, specs, cfg)
        owner.unlink()  # not part of the result
    return summary


def _write(tmp: Path, results, rows, summary, sites, specs, cfg: BenchmarkConfig) -> None:
    import pandas as pd

    from uivnav.evaluate.plots import (
        plot_bars,
        plot_class_histograms,
        plot_coverage,
        plot_trajectories,
        plot_trajectory_grid,
    )
    from uivnav.evaluate.report import write_report

    runs_dir = tmp / "runs"
    runs_dir.mkdir()
    for r in results:
        row = r["row"]
        np.savez_compressed(
            runs_dir / f"{row['site']}__{row['method']}__s{row['seed']}.npz",
            poses=r["poses"],
            path=r["path"],
            actions=r["actions"],
            surge=r["surge"],
            curve=r["curve"],
        )
    pd.DataFrame(rows, columns=list(CSV_COLUMNS)).to_csv(tmp / "metrics.csv", index=False)
    curves = [
        (r["row"]["site"], r["row"]["method"], r["row"]["seed"], float(d), float(share))
        for r in results
        for d, share in r["curve"]
    ]
    pd.DataFrame(curves, columns=list(CURVE_COLUMNS)).to_csv(
        tmp / "curves.csv", index=False, float_format="%.4f"
    )
    (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    first = {}
    for r in results:  # the lowest seed of each (site, method) is drawn
        first.setdefault((r["row"]["site"], r["row"]["method"]), r)
    figures = []
    for site, _ in sites:
        flown = {
            spec.name: first[(site.name, spec.name)]
            for spec in specs
            if (site.name, spec.name) in first
        }
        name = f"trajectories_{site.name}.png"
        plot_trajectories(site, flown, summary["sites"][site.name], tmp / name)
        figures.append(name)
    plot_trajectory_grid(
        [s for s, _ in sites], first, [s.name for s in specs], tmp / "trajectories.png", summary
    )
    plot_bars(summary, [s.name for s in specs], tmp / "bars.png")
    plot_coverage(summary, results, [s.name for s in specs], tmp / "coverage.png")
    plot_class_histograms(
        summary, [s.name for s in specs], cfg.vehicle.actions, tmp / "classes.png"
    )
    write_report(tmp / "report.md", summary, [s.name for s in specs], figures, cfg)
