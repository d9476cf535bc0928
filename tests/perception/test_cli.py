import json

import numpy as np
import pytest
from PIL import Image

from uivnav.cli import main


def test_dataset_command(tmp_path, tiny_dataset):
    argv = ["dataset", "--out", str(tmp_path), "--sites", "1", "--frames", "2", "--seed", "1"]
    argv += ["--width", "32", "--height", "24", "--site-size", "12,9"]
    assert main(argv) == 0
    ours = np.asarray(Image.open(tmp_path / "rgb" / "000001.png"))
    np.testing.assert_array_equal(ours, np.asarray(Image.open(tiny_dataset / "rgb" / "000001.png")))
    assert main([*argv[:-2], "--site-size", "12"]) == 2


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_dataset):
    import shutil

    root = tmp_path_factory.mktemp("cli")
    data, out = root / "data", root / "runs"
    shutil.copytree(tiny_dataset, data)
    for task in ("depth", "seg"):
        argv = [f"train-{task}", "--data", str(data), "--out", str(out), "--preset", "tiny"]
        assert main([*argv, "--epochs", "1", "--batch-size", "4", "--threads", "1"]) == 0
    return data, out


def test_train_writes_checkpoints_onnx_and_report(trained, capsys):
    data, out = trained
    for task in ("depth", "seg"):
        assert (out / f"{task}.pt").is_file() and (out / f"{task}.onnx").is_file()
        metrics = json.loads((out / f"{task}_metrics.json").read_text())
        assert metrics["history"][0]["epoch"] == 1
    import torch

    raw = torch.load(out / "seg.pt", weights_only=True)
    assert raw["train"]["command"].startswith("uivnav train-seg --data")
    assert raw["train"]["n_train"] + raw["train"]["n_val"] == 9
    assert not set(raw["train"]["train_sites"]) & set(raw["train"]["val_sites"])
    assert raw["ooi"] == "oyster"


def test_ir_eval_and_panel(trained, tmp_path, capsys):
    data, out = trained
    models = ["--depth-model", str(out / "depth.onnx"), "--seg-model", str(out / "seg.pt")]
    assert main(["ir", "--dataset", str(data)]) == 0
    assert Image.open(data / "ir" / "000000.png").size == (32, 24)
    assert main(["ir", "--dataset", str(data), "--subdir", "ir_pred", *models]) == 0
    assert len(list((data / "ir_pred").glob("*.png"))) == 9
    js = tmp_path / "eval.json"
    assert main(["perception-eval", "--data", str(data), "--json", str(js), *models]) == 0
    res = json.loads(js.read_text())
    assert res["frames"] == 9 and {"abs_rel", "delta1"} <= set(res["depth"])
    assert "iou" in res["seg"] and res["perception"]["source"] == "onnx"
    panel = tmp_path / "stages.png"
    rc = main(["perception-panel", "--data", str(data), "--out", str(panel), "--frames", "2",
               *models])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    assert np.asarray(Image.open(panel)).shape[2] in (3, 4)


def test_bad_inputs_exit_2(trained, tmp_path, capsys):
    data, out = trained
    assert main(["train-depth", "--data", str(tmp_path)]) == 2
    assert "not a dataset folder" in capsys.readouterr().err
    bad = ["--depth-model", str(out / "seg.pt"), "--seg-model", str(out / "seg.pt")]
    assert main(["perception-eval", "--data", str(data), *bad]) == 2
    assert "expected a 'depth'" in capsys.readouterr().err
    assert main(["train-seg", "--data", str(data), "--widths", "a,b"]) == 2
