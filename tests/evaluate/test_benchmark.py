"""The benchmark end to end on a tiny site, the method registry and every bad input."""

import json

import numpy as np
import pandas as pd
import pytest

from uivnav.cli import main
from uivnav.errors import UivnavError
from uivnav.evaluate import benchmark as bench
from uivnav.evaluate.benchmark import (
    CSV_COLUMNS,
    METHODS,
    BenchmarkConfig,
    MethodSpec,
    register_method,
    run_benchmark,
)
from uivnav.sim.metrics import pitch_metrics
from uivnav.sim.scenarios import Canvas
from uivnav.sim.world import StartPose, save_site


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    c = Canvas(30.0, 20.0, 0.25)
    c.ooi = c.ellipse(15.0, 10.0, 7.0, 4.0)
    c.obstacle = c.disc(22.0, 15.0, 1.2)
    site = c.site("tiny_reef", "oyster", StartPose(3.0, 10.0, 0.0, 4.0))
    return str(save_site(site, tmp_path_factory.mktemp("world") / "tiny_reef.yaml"))


@pytest.fixture(scope="module")
def result(world, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "out"
    cfg = BenchmarkConfig(
        worlds=[world], methods=["bcd", "bb", "bcd-full"], seeds=2, budget_m=30.0, out=str(out),
        workers=2, progress=False,
    )  # fmt: skip
    return out, run_benchmark(cfg)


def test_writes_every_file(result):
    out, _ = result
    for name in ("metrics.csv", "curves.csv", "summary.json", "report.md", "bars.png",
                 "trajectories.png", "coverage.png", "classes.png"):  # fmt: skip
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "trajectories_tiny_reef.png").is_file()
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs == sorted(
        f"tiny_reef__{m}__s{s}.npz" for m in ("bb", "bcd", "bcd-full") for s in (0, 1)
    )
    with np.load(out / "runs" / "tiny_reef__bb__s0.npz") as npz:
        assert npz["poses"].shape[1] == 5 and npz["path"].shape[1] == 3
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".out.")]  # no temp left


def test_metrics_csv_has_one_row_a_run(result):
    out, _ = result
    df = pd.read_csv(out / "metrics.csv")
    assert list(df.columns) == list(CSV_COLUMNS)
    assert list(zip(df.method, df.seed, strict=True)) == [
        ("bcd", 0),
        ("bcd", 1),
        ("bb", 0),
        ("bb", 1),
        ("bcd-full", 0),
        ("bcd-full", 1),
    ]
    for method in ("bb", "bcd"):  # one budget for every method: BCD is cut at it
        runs = df[df.method == method]
        assert (runs.path_length_m >= 30.0).all() and (runs.path_length_m < 32.0).all(), method
        assert (runs.termination == "budget").all() and (runs.budget_m == 30.0).all(), method
    full = df[df.method == "bcd-full"]  # the reference row flies BCD's whole plan
    assert (full.termination == "done").all() and (full.collisions == 0).all()
    assert (full.site_coverage >= 0.95).all() and (full.ooi_imaged_share >= 0.95).all()
    assert full.budget_m.isna().all() and (full.path_length_m > 60.0).all()
    assert (full.distance_to_90_m <= full.path_length_m).all()


def test_curves_csv_holds_every_run_rising_to_its_share(result):
    out, _ = result
    df = pd.read_csv(out / "metrics.csv")
    curves = pd.read_csv(out / "curves.csv")
    assert list(curves.columns) == ["site", "method", "seed", "distance_m", "ooi_imaged_share"]
    for (method, seed), curve in curves.groupby(["method", "seed"]):
        row = df[(df.method == method) & (df.seed == seed)].iloc[0]
        assert (np.diff(curve.distance_m) <= 2.0 + 1e-3).all()  # sampled at least every 2 m
        assert (np.diff(curve.ooi_imaged_share) >= 0).all()  # a curve never falls
        assert curve.ooi_imaged_share.iloc[-1] == pytest.approx(row.ooi_imaged_share, abs=1e-4)
        assert curve.distance_m.iloc[-1] == pytest.approx(row.path_length_m, abs=1e-3)


def test_summary_and_report(result):
    out, summary = result
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    site = summary["sites"]["tiny_reef"]
    df = pd.read_csv(out / "metrics.csv")
    bb = df[df.method == "bb"]
    assert site["methods"]["bb"]["ooi_fraction"] == pytest.approx(bb.ooi_fraction.mean())
    assert site["methods"]["bcd-full"]["flies_budget"] is False
    assert site["oyster_site"] and site["budget_m"] == 30.0
    head = summary["headline"]
    assert head["bcd"]["ooi_fraction_vs_bcd"] == pytest.approx(1.0)
    expect = bb.ooi_fraction.mean() / df[df.method == "bcd"].ooi_fraction.mean()
    assert head["bb"]["ooi_fraction_vs_bcd"] == pytest.approx(expect)
    report = (out / "report.md").read_text()
    assert "uivnav benchmark --world" in report and "--methods bcd,bb" in report
    assert "1.36×" in report and "−29%" in report and "−70%" in report
    assert "trajectories_tiny_reef.png" in report


def test_the_classes_flown_are_summarised_from_the_runs(result):
    out, summary = result
    df = pd.read_csv(out / "metrics.csv")
    for method in ("bb", "bcd"):
        acts = [np.load(out / "runs" / f"tiny_reef__{method}__s{s}.npz")["actions"] for s in (0, 1)]
        flat = np.concatenate(acts).astype(int)
        entry = summary["classes"][method]
        assert entry["periods"] == len(flat) == df[df.method == method].steps.sum()
        for axis, k in (("yaw", 0), ("pitch", 1)):
            shares = np.bincount(flat[:, k], minlength=7) / len(flat)
            assert entry[axis] == pytest.approx(shares, abs=1e-4)
        assert entry["yaw_tv_to_expert"] is None  # no expert flown
        runs = df[df.method == method]
        assert entry["pitch_max_deg"] == pytest.approx(runs.pitch_max_deg.max())
        assert ((runs.pitch_extreme_share >= 0) & (runs.pitch_extreme_share <= 1)).all()
    assert "## Yaw and pitch classes flown" in (out / "report.md").read_text()


def test_class_summary_distance_to_the_expert():
    def run(method, site, pitch):
        acts = np.stack([np.full(len(pitch), 3), pitch], axis=1).astype(np.int8)
        row = {"method": method, "site": site, "steps": len(pitch)}
        row |= pitch_metrics(acts, np.zeros((len(pitch) + 1, 5)))  # as fly() reports them
        return {"row": row, "actions": acts}

    results = [
        run("expert", "a", np.array([3, 3, 2, 4])),
        run("expert", "b", np.array([3, 3])),
        run("porpoise", "a", np.array([0, 6, 0, 6])),
        run("porpoise", "b", np.array([3, 3])),
    ]
    classes = bench.class_summary(results, ["porpoise", "expert"])
    assert list(classes) == ["porpoise", "expert"]
    p = classes["porpoise"]
    assert p["pitch_extreme_share"] == pytest.approx(4 / 6)
    assert p["pitch_flip_share"] == pytest.approx(3 / 4)  # 3 flips of 4 consecutive pairs
    assert p["pitch_tv_to_expert"] == pytest.approx((1.0 + 0.0) / 2)  # disjoint on a, same on b
    assert p["yaw_tv_to_expert"] == 0.0 and classes["expert"]["pitch_tv_to_expert"] == 0.0


def test_rerun_replaces_a_previous_result(world, tmp_path):
    out = tmp_path / "again"
    cfg = BenchmarkConfig(worlds=[world], methods=["bb"], seeds=1, budget_m=5.0, out=str(out),
                          workers=1, progress=False)  # fmt: skip
    run_benchmark(cfg)
    (out / "stale.txt").write_text("old")
    run_benchmark(cfg)
    assert not (out / "stale.txt").exists() and (out / "summary.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again"]


def test_the_next_run_removes_what_killed_runs_left(world, tmp_path, capsys):
    """A temporary folder whose owner (this host, a process gone) was killed is removed and
    named in one line; a live run's, another host's and other kinds' stay."""
    import os
    import socket
    import subprocess
    import sys

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    host = socket.gethostname()
    owners = {
        ".o.tmp-killed": f"{host} {gone.stdout.strip()}",
        ".o.tmp-live": f"{host} {os.getpid()}",
        ".o.tmp-away": f"not-{host} {gone.stdout.strip()}",
        ".o.tmp-other": None,
        ".p.tmp-killed": f"{host} {gone.stdout.strip()}",
    }
    for name, owner in owners.items():
        (tmp_path / name).mkdir()
        if owner:
            (tmp_path / name / bench.OWNER_FILE).write_text(owner)
    run_benchmark(BenchmarkConfig(worlds=[world], methods=["bb"], seeds=1, budget_m=5.0,
                                  out=str(tmp_path / "o"), workers=1, progress=False))  # fmt: skip
    said = f"removed 1 folder(s) that killed benchmark runs left beside {tmp_path / 'o'}: "
    assert said + ".o.tmp-killed\n" in capsys.readouterr().err
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == [".o.tmp-away", ".o.tmp-live", ".o.tmp-other", ".p.tmp-killed", "o"]
    assert not (tmp_path / "o" / bench.OWNER_FILE).exists()


def test_failure_midway_leaves_nothing(world, tmp_path, monkeypatch):
    def boom(task):
        raise RuntimeError("worker died")

    monkeypatch.setattr(bench, "_fly_one", boom)
    out = tmp_path / "never"
    with pytest.raises(UivnavError, match="5 of 5 tasks failed twice"):
        run_benchmark(BenchmarkConfig(worlds=[world], methods=["bcd"], out=str(out), workers=1,
                                      progress=False))  # fmt: skip
    assert list(tmp_path.iterdir()) == []


def test_unknown_and_unavailable_methods_are_refused(world, tmp_path):
    with pytest.raises(
        UivnavError, match=r"unknown method 'expertt'; available: bcd, bcd-full, bb"
    ):
        run_benchmark(BenchmarkConfig(worlds=[world], methods=["expertt"], out=str(tmp_path / "o")))
    register_method(MethodSpec("later", "plugged in later", "uivnav.nowhere:factory"))
    try:
        with pytest.raises(UivnavError, match=r"method 'later' is not available.*available: bcd"):
            run_benchmark(BenchmarkConfig(worlds=[world], methods=["later"], out=str(tmp_path)))
        assert "later" not in bench.available_methods()
    finally:
        METHODS.pop("later")
    assert not (tmp_path / "o").exists()


def test_bad_inputs(world, tmp_path):
    with pytest.raises(UivnavError, match="unknown scenario 'atlantis'"):
        run_benchmark(BenchmarkConfig(scenarios=["atlantis"], out=str(tmp_path / "a")))
    with pytest.raises(UivnavError, match="does not exist"):
        run_benchmark(BenchmarkConfig(worlds=[str(tmp_path / "missing.yaml")], out=str(tmp_path)))
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: [unclosed")
    with pytest.raises(UivnavError, match="not valid YAML"):
        run_benchmark(BenchmarkConfig(worlds=[str(broken)], out=str(tmp_path / "b")))
    for budget in (0.0, -5.0, float("nan")):
        with pytest.raises(UivnavError, match="budget_m"):
            BenchmarkConfig(budget_m=budget)
    with pytest.raises(UivnavError, match="seeds"):
        BenchmarkConfig(seeds=0)
    with pytest.raises(UivnavError, match="workers"):
        BenchmarkConfig(workers=0)
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder")
    with pytest.raises(UivnavError, match="cannot write the output folder"):
        run_benchmark(BenchmarkConfig(worlds=[world], methods=["bcd"], out=str(blocker / "x")))
    with pytest.raises(UivnavError, match="exists and is not a folder"):
        run_benchmark(BenchmarkConfig(worlds=[world], methods=["bcd"], out=str(blocker)))
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("precious")
    with pytest.raises(UivnavError, match="holds no benchmark results"):
        run_benchmark(BenchmarkConfig(worlds=[world], methods=["bcd"], out=str(busy)))
    assert (busy / "thesis.tex").read_text() == "precious"


def test_cli(world, tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["benchmark", "--world", world, "--methods", "bb", "--seeds", "1", "--budget-m", "10",
            "--out", str(out), "--workers", "1"]  # fmt: skip
    assert main(argv) == 0
    assert (out / "report.md").is_file()
    assert main(["benchmark", "--world", world, "--methods", "nope", "--out", str(out)]) == 2
    assert "error: unknown method 'nope'" in capsys.readouterr().err
    assert main(["benchmark", "--scenario", "atlantis", "--out", str(tmp_path / "z")]) == 2
    assert main(["benchmark", "--world", world, "--budget-m", "-1"]) == 2
    err = capsys.readouterr().err
    assert "error: unknown scenario" in err and "error: budget_m" in err


@pytest.mark.parametrize("bad", ["0", "-2", "nan", "inf"])
def test_a_budget_that_is_not_a_positive_distance_is_one_line_and_exit_2(world, bad, capsys):
    assert main(["benchmark", "--world", world, "--methods", "bb", "--budget-m", bad]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: budget_m must be a positive number") and "\n" not in err


def test_a_site_without_ooi_scores_empty_shares(tmp_path):
    c = Canvas(20.0, 12.0, 0.25)
    site = c.site("bare", "oyster", StartPose(3.0, 6.0, 0.0, 4.0))
    world = str(save_site(site, tmp_path / "bare.yaml"))
    out = tmp_path / "bare_out"
    summary = run_benchmark(BenchmarkConfig(worlds=[world], methods=["bb"], seeds=1,
                                            budget_m=10.0, out=str(out), workers=1,
                                            progress=False))  # fmt: skip
    row = pd.read_csv(out / "metrics.csv").iloc[0]
    assert np.isnan(row.ooi_imaged_share) and np.isnan(row.distance_to_50_m)
    assert row.ooi_fraction == 0.0
    assert summary["sites"]["bare"]["methods"]["bb"]["ooi_imaged_share"] is None
    assert "| – |" in (out / "report.md").read_text()


def test_generated_validation_sites_are_fixed_and_only_added_when_asked():
    sites = bench._resolve_sites(BenchmarkConfig(generated=2))
    assert [s.name for s, _ in sites] == ["generated_000", "generated_001"]
    assert all(oyster for _, oyster in sites)
    assert [(s.width_m, s.height_m) for s, _ in sites] == [(60.0, 40.0), (40.0, 30.0)]
    again = bench._resolve_sites(BenchmarkConfig(generated=1))[0][0]
    assert np.array_equal(again.classes, sites[0][0].classes)  # same site every time
    with_scenario = bench._resolve_sites(BenchmarkConfig(scenarios=["pool"], generated=1))
    assert [s.name for s, _ in with_scenario] == ["pool", "generated_000"]
    tanks = bench._resolve_sites(BenchmarkConfig(tanks=1))
    assert [(s.name, oyster) for s, oyster in tanks] == [("tank_000", False)]  # not headline
    with pytest.raises(UivnavError, match="generated"):
        BenchmarkConfig(generated=-1)
    with pytest.raises(UivnavError, match="tanks"):
        BenchmarkConfig(tanks=1.5)
    with pytest.raises(UivnavError, match="generated"):
        BenchmarkConfig(generated=True)
    later = bench._resolve_sites(BenchmarkConfig(generated=1, first_site=1))[0][0]
    assert later.name == "generated_001" and np.array_equal(later.classes, sites[1][0].classes)
    with pytest.raises(UivnavError, match="first_site"):
        BenchmarkConfig(generated=1, first_site=-1)
