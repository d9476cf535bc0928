"""Tasks on local processes and on a local Ray of 2 CPUs: same results, one retry, a report of
what failed, cancellation, and the one-line errors for a bad address or a missing Ray."""

import sys
import time

import flaky_tasks
import pandas as pd
import pytest
from flaky_tasks import flaky

from uivnav.cli import main
from uivnav.errors import UivnavError
from uivnav.evaluate import benchmark as bench
from uivnav.evaluate.benchmark import BenchmarkConfig, run_benchmark
from uivnav.evaluate.reproduce import MODELS_DIR
from uivnav.io.frames import read_frames
from uivnav.parallel import tasks
from uivnav.parallel.tasks import RAY_MISSING, RayConfig, failure_report, run_all, run_tasks
from uivnav.perception import dataset
from uivnav.perception.dataset import DatasetConfig, make_dataset
from uivnav.policy.dagger import DaggerConfig, _flight
from uivnav.sim.scenarios import Canvas
from uivnav.sim.world import StartPose, save_site


def _items(tmp_path, values):
    return [(str(tmp_path / f"try_{i}"), v) for i, v in enumerate(values)], [
        f"item{i}" for i in range(len(values))
    ]


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray of 2 CPUs for the module (started through the code under test)."""
    ray = pytest.importorskip("ray")
    ray.cloudpickle.register_pickle_by_value(flaky_tasks)  # tests are no package
    cfg = RayConfig("local", num_cpus=2)
    tasks.connect(cfg)
    assert ray.cluster_resources()["CPU"] == 2
    yield cfg
    tasks.disconnect()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    c = Canvas(16.0, 12.0, 0.25)
    c.ooi = c.ellipse(8.0, 6.0, 4.0, 2.0)
    c.obstacle = c.disc(13.0, 9.0, 0.8)
    site = c.site("tiny_ray_reef", "oyster", StartPose(2.0, 6.0, 0.0, 4.0))
    return str(save_site(site, tmp_path_factory.mktemp("world") / "tiny_ray_reef.yaml"))


@pytest.mark.parametrize("workers", [1, 2])
def test_local_retry_once_then_report_by_name(tmp_path, workers):
    items, names = _items(tmp_path, [1, -1, 3])
    values, failed = run_all(flaky, items, names, workers=workers, progress=False)
    assert values == [2, 6]  # the rest kept; items 0 and 2 succeeded on their second try
    assert [(o.index, o.name) for o in failed] == [(1, "item1")]
    assert failed[0].error == "ValueError: negative value -1"
    line = failure_report(failed, 3)
    assert line == "1 of 3 tasks failed twice: item1 (ValueError: negative value -1)"


@pytest.mark.slow
def test_benchmark_keeps_the_runs_that_did_not_fail(world, tmp_path, monkeypatch, capsys):
    fly = bench._fly_one

    def fails_for_seed_1(task):
        if task.method == "random" and task.seed == 1:
            raise RuntimeError("boom")
        return fly(task)

    monkeypatch.setattr(bench, "_fly_one", fails_for_seed_1)
    run_benchmark(BenchmarkConfig(worlds=[world], methods=["bcd", "random"], seeds=2,
                                  budget_m=6.0, camera_size=(32, 24), workers=1, progress=False,
                                  out=str(tmp_path / "b")))  # fmt: skip
    rows = pd.read_csv(tmp_path / "b" / "metrics.csv")
    assert list(zip(rows.method, rows.seed, strict=True)) == [("bcd", 0), ("bcd", 1), ("random", 0)]
    err = capsys.readouterr().err
    assert "warning: 1 of 4 tasks failed twice: tiny_ray_reef/random/s1 (RuntimeError: boom)" in err


def test_dataset_names_the_failed_site_and_writes_the_others(tmp_path, monkeypatch):
    render = dataset._render_site

    def fails_for_site_1(job):
        if job[1] == 1:
            raise RuntimeError("boom")
        return render(job)

    cfg = DatasetConfig(out=str(tmp_path / "d"), sites=3, frames=2, width=32, height=24,
                        site_size_m=(12.0, 10.0), progress=False)  # fmt: skip
    monkeypatch.setattr(dataset, "_render_site", fails_for_site_1)
    with pytest.raises(UivnavError, match=r"1 of 3 tasks failed twice: gen_s0_0001 \(Runtime"):
        make_dataset(cfg)
    assert sorted(set(read_frames(cfg.out)["world"])) == ["gen_s0_0000", "gen_s0_0002"]
    monkeypatch.setattr(dataset, "_render_site", render)
    make_dataset(cfg)  # the rerun renders the missing site
    assert len(read_frames(cfg.out)) == 6


@pytest.mark.slow
def test_ray_retry_once_then_report_by_name(tmp_path, local_ray):
    items, names = _items(tmp_path, [1, -1, 3, 4])
    outcomes = list(run_tasks(flaky, items, names, ray=local_ray, ordered=True, progress=False))
    assert [o.index for o in outcomes] == [0, 1, 2, 3]  # ordered, whatever finished first
    assert [o.value for o in outcomes if o.ok] == [2, 6, 8]
    assert [(o.name, o.error) for o in outcomes if not o.ok] == [
        ("item1", "ValueError: negative value -1")
    ]


@pytest.mark.slow
def test_benchmark_on_ray_equals_local(world, tmp_path, local_ray):
    common = dict(
        worlds=[world], methods=["bcd", "random"], seeds=2, budget_m=12.0,
        camera_size=(32, 24), progress=False,
    )  # fmt: skip
    run_benchmark(BenchmarkConfig(out=str(tmp_path / "local"), workers=1, **common))
    run_benchmark(BenchmarkConfig(out=str(tmp_path / "ray"), ray=local_ray, **common))
    here, there = (pd.read_csv(tmp_path / d / "metrics.csv") for d in ("local", "ray"))
    assert len(here) == 4
    pd.testing.assert_frame_equal(here.drop(columns="wall_s"), there.drop(columns="wall_s"))
    for npz in (tmp_path / "local" / "runs").iterdir():
        assert npz.read_bytes() == (tmp_path / "ray" / "runs" / npz.name).read_bytes()


@pytest.mark.slow
def test_dataset_on_ray_is_byte_identical(tmp_path, local_ray):
    common = dict(sites=2, tanks=1, frames=3, width=32, height=24, site_size_m=(12.0, 10.0))
    make_dataset(DatasetConfig(out=str(tmp_path / "local"), progress=False, **common))
    make_dataset(DatasetConfig(out=str(tmp_path / "ray"), ray=local_ray, progress=False, **common))
    files = sorted(p.relative_to(tmp_path / "local") for p in (tmp_path / "local").rglob("*.*"))
    assert len(files) == 2 + 3 * 9  # frames.csv, dataset.json, and rgb, depth, seg of 9 frames
    for f in files:
        assert (tmp_path / "local" / f).read_bytes() == (tmp_path / "ray" / f).read_bytes(), f


@pytest.mark.slow
def test_dagger_flight_on_ray_equals_local(tmp_path, local_ray):
    cfg = DaggerConfig(dataset=str(tmp_path), profile="tiny", steps=4)
    jobs = [(cfg, MODELS_DIR / "policy.onnx", stream, 0, 0, True) for stream in (1, 2)]
    here, _ = run_all(_flight, jobs, ["eval", "collect"], progress=False)
    there, failed = run_all(_flight, jobs, ["eval", "collect"], ray=local_ray, progress=False)
    assert not failed and len(here) == len(there) == 2
    for a, b in zip(here, there, strict=True):
        assert a[0].metrics == b[0].metrics and (a[0].poses == b[0].poses).all()
        assert all((x == y).all() for x, y in zip(a[-2], b[-2], strict=True))
    assert len(here[1][0].frames) > 0 and len(here[1][-2]) == len(here[1][0].frames)


@pytest.mark.slow
def test_closing_early_cancels_the_ray_tasks(local_ray):
    # the last test of the module: cancelling disconnects the Ray this module connected to
    ray = pytest.importorskip("ray")
    t0 = time.monotonic()
    outcomes = run_tasks(time.sleep, [0, 60, 60, 60], list("abcd"), ray=local_ray, progress=False)
    assert next(outcomes).name == "a"
    outcomes.close()  # what Ctrl-C does on the way out
    assert time.monotonic() - t0 < 30
    assert not ray.is_initialized()


@pytest.mark.parametrize(
    "command",
    [
        ["benchmark", "--methods", "bb", "--seeds", "1"],
        ["dataset", "--sites", "1", "--frames", "1"],
        ["dagger", "--profile", "tiny"],
        ["reproduce", "--profile", "tiny"],
    ],
)
def test_unreachable_address_is_one_line_before_any_work(command, world, tmp_path, capsys):
    pytest.importorskip("ray")
    out = tmp_path / "never"
    extra = {"benchmark": ["--world", world], "dagger": ["--dataset", str(tmp_path)]}
    t0 = time.monotonic()
    code = main([*command, *extra.get(command[0], []), "--out", str(out), "--ray", "127.0.0.1:1"])
    assert code == 2 and time.monotonic() - t0 < 10
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: cannot reach the Ray cluster at '127.0.0.1:1'")
    assert len(err.splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob(".never*"))


def test_ray_not_installed_names_the_extra(world, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(UivnavError, match="install the ray extra"):
        tasks.import_ray()
    code = main(["dataset", "--sites", "1", "--frames", "1", "--out", str(tmp_path / "d"),
                 "--ray"])  # fmt: skip
    assert code == 2
    assert capsys.readouterr().err.strip() == f"error: {RAY_MISSING}"


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"address": ""}, "must be 'local', 'auto' or HOST:PORT"),
        ({"address": "head-node"}, "HOST:PORT or ray://HOST:PORT, got 'head-node'"),
        ({"address": "ray://head:99999"}, "got 'ray://head:99999'"),
        ({"num_cpus": 0}, "integer in 1..4096, got 0"),
        ({"num_cpus": float("nan")}, "got nan"),
        ({"address": "10.0.0.1:6379", "num_cpus": 2}, "applies to a local Ray only"),
    ],
)
def test_bad_ray_config_quotes_the_value(kwargs, message):
    with pytest.raises(UivnavError, match=message.replace("(", r"\(").replace(")", r"\)")):
        RayConfig(**kwargs)


def test_ray_cpus_needs_ray(tmp_path, capsys):
    assert main(["benchmark", "--out", str(tmp_path / "b"), "--ray-cpus", "2"]) == 2
    assert "--ray-cpus needs --ray" in capsys.readouterr().err
