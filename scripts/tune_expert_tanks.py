"""Fly the programmed expert on generated tanks that are not the benchmark's (the tanks the
confined-water teacher was tuned on: seeds 97000 + k), budget 2 × each tank's diagonal, and print
its collisions and OOI fraction (docs/safety.md).

Usage: .venv/bin/python scripts/tune_expert_tanks.py N_TANKS SEEDS [confined=0|1] [FIELD=VALUE ...]
"""

import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

from uivnav.evaluate.benchmark import default_budget_m  # noqa: E402
from uivnav.label.expert import ExpertConfig, ExpertController  # noqa: E402
from uivnav.sim.camera import CameraConfig  # noqa: E402
from uivnav.sim.rollout import fly  # noqa: E402
from uivnav.sim.scenarios import generate_tank  # noqa: E402

TUNING_TANK_SEED = 97000  # the benchmark's tanks are 95000 + k


def one(args):
    """One flight: tank k, seed, expert field overrides."""
    k, seed, overrides = args
    site = generate_tank(
        np.random.default_rng(TUNING_TANK_SEED + k), "oyster", name=f"tune_{k:03d}"
    )
    cfg = ExpertConfig(**overrides)
    ctrl = ExpertController(camera=CameraConfig(), config=cfg)
    run = fly(site, ctrl, budget_m=default_budget_m(site), seed=seed)
    stops = int((run.surge == 0).sum())
    return (
        k,
        seed,
        run.termination,
        run.metrics["ooi_fraction"],
        run.metrics["path_length_m"],
        stops,
    )


if __name__ == "__main__":
    n, seeds = int(sys.argv[1]), int(sys.argv[2])
    over = {}
    for kv in sys.argv[3:]:
        key, v = kv.split("=")
        over[key] = (v == "1") if key == "confined" else float(v)
    jobs = [(k, s, over) for k in range(n) for s in range(seeds)]
    with ProcessPoolExecutor(2) as ex:
        rows = list(ex.map(one, jobs))
    for r in rows:
        print(*r)
    col = sum(r[2] == "collision" for r in rows)
    ooi = [r[3] for r in rows if r[2] != "collision"]
    print(
        f"overrides {over}: collisions {col}/{len(rows)}; median OOI fraction (non-collided) "
        f"{np.median(ooi):.3f}; stops median {np.median([r[5] for r in rows])}"
    )
