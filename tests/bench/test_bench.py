import json
import sys

import numpy as np
import pytest

from uivnav.bench.perception import PerceptionBench, bench_perception
from uivnav.bench.pipeline import PipelineBench, bench_pipeline
from uivnav.bench.render import RenderBench, bench_render
from uivnav.bench.timing import time_calls, write_result
from uivnav.cli import main
from uivnav.errors import UivnavError


def test_time_calls_times_only_after_the_warmup_and_cycles_the_inputs():
    seen = []
    timed = time_calls(seen.append, ["a", "b", "c"], frames=4, warmup=2)
    assert seen == ["a", "b", "c", "a", "b", "c"]  # warm-up a, b; timed c, a, b, c
    assert timed.wall.shape == timed.cpu.shape == (4,) and (timed.wall >= 0).all()
    stats = timed.stats("x")
    assert set(stats) == {"x_ms", "x_p90_ms", "x_min_ms", "x_hz", "x_cpu_ms"}
    assert stats["x_min_ms"] <= stats["x_ms"] <= stats["x_p90_ms"]
    with pytest.raises(UivnavError, match="frames"):
        time_calls(seen.append, [], frames=1)
    with pytest.raises(UivnavError, match="frames"):
        time_calls(seen.append, [1], frames=0)


def test_write_result_is_atomic_json_and_optional(tmp_path):
    res = {"a": 1}
    assert write_result(res, None) is res
    write_result(res, tmp_path / "sub" / "r.json")
    assert json.loads((tmp_path / "sub" / "r.json").read_text()) == res
    (tmp_path / "file").write_text("")
    with pytest.raises(UivnavError, match="cannot write"):
        write_result(res, tmp_path / "file" / "r.json")


def test_render_bench_reports_fps_and_cpu():
    res = bench_render(RenderBench(frames=10, warmup=1, width=32, height=24))
    assert res["render_fps"] > 0 and res["mean_fps"] > 0 and res["cpu_s_per_frame"] > 0
    assert (res["width"], res["height"], res["frames"]) == (32, 24, 10)
    with pytest.raises(UivnavError, match="frames"):
        RenderBench(frames=5)
    with pytest.raises(UivnavError, match="unknown scenario"):
        bench_render(RenderBench(frames=10, scenario="nowhere"))


def test_perception_bench_random_init_and_foreign_onnx(tmp_path):
    pytest.importorskip("torch")
    res = bench_perception(PerceptionBench(preset="tiny", width=32, height=24, frames=5, warmup=1))
    assert res["weights"] == "random-init" and res["perception_ms"] > 0 and res["ir_ms"] > 0
    assert res["perception_p90_ms"] >= res["perception_ms"] >= res["perception_min_ms"]
    assert res["depth_ms"] > 0 and res["seg_ms"] > 0 and "torch_eager_ms" in res
    from uivnav.perception.nets import Checkpoint, build, preset
    from uivnav.perception.onnx_io import export_onnx

    paths = []
    for kind in ("depth", "seg"):
        cfg = preset("tiny", kind, input_size=(24, 32))
        paths.append(str(export_onnx(build(cfg, 0), Checkpoint(cfg), tmp_path / f"{kind}.onnx")))
    res = bench_perception(PerceptionBench(*paths, width=32, height=24, frames=5, warmup=1))
    assert res["weights"]["depth"].endswith("depth.onnx") and "torch_eager_ms" not in res
    with pytest.raises(UivnavError, match="both"):
        PerceptionBench(depth_model=paths[0])


def test_pipeline_bench_reports_the_contract_keys(tmp_path):
    pytest.importorskip("torch")
    cfg = PipelineBench(
        backbones=("default", "small_cnn"), frames=3, warmup=1, threads=1, width=32, height=24,
        perception_preset="tiny", models_dir=str(tmp_path), progress=False,
    )  # fmt: skip
    res = bench_pipeline(cfg)
    for key in ("pipeline_ms", "pipeline_p90_ms", "pipeline_hz", "perception_ms"):
        assert res[key] > 0, key
    assert res["weights"].startswith("random-init") and res["default_backbone"] == "small_cnn"
    assert res["by_backbone"]["small_cnn"]["policy_ms"] > 0
    with pytest.raises(UivnavError, match="vgg"):
        PipelineBench(backbones=("vgg",))


def test_bench_commands_print_and_write_json(tmp_path, capsys):
    pytest.importorskip("torch")
    out = tmp_path / "perception.json"
    argv = ["bench", "perception", "--json", str(out), "--preset", "tiny", "--frames", "5"]
    assert main([*argv, "--warmup", "1", "--width", "32", "--height", "24", "--threads", "1"]) == 0
    res = json.loads(out.read_text())
    assert {"perception_ms", "perception_p90_ms", "ir_ms"} <= set(res)
    assert res["weights"] == "random-init" and res["command"].startswith("uivnav bench perception")
    assert json.loads(capsys.readouterr().out) == res
    assert main(["bench", "pipeline", "--backbones", "vgg"]) == 2
    assert "unknown backbone" in capsys.readouterr().err


def test_shipped_pipeline_bench_needs_no_torch_for_the_default_backbone(monkeypatch):
    from uivnav.policy.navigator import MANIFEST, MODELS_DIR

    if not (MODELS_DIR / MANIFEST).is_file():
        pytest.skip("no shipped models")
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch now fails
    cfg = PipelineBench(backbones=("default",), frames=2, warmup=1, progress=False)
    res = bench_pipeline(cfg)
    assert res["weights"] == "shipped models" and res["pipeline_ms"] > 0
    assert np.isfinite(res["by_backbone"][res["default_backbone"]]["policy_ms"])
