import json

import pytest
import torch

from uivnav.errors import UivnavError
from uivnav.policy.model import load_checkpoint
from uivnav.policy.train import TrainConfig, train_policy


def _cfg(ds, out, **kw):
    base = dict(dataset=str(ds), out=str(out), profile="tiny", batch_size=16, progress=False)
    return TrainConfig(**(base | kw))


def test_tiny_training_learns_the_rule_above_chance(rule_dataset, tmp_path):
    res = train_policy(_cfg(rule_dataset, tmp_path / "run", epochs=4, command="uivnav test"))
    m = res.metrics
    # chance is 1/7 per axis (the majority class is ~1/2); the rule is learnt well above both
    assert m["yaw_exact"] >= 0.8 and m["pitch_exact"] >= 0.8, m
    assert m["yaw_within1"] >= m["yaw_exact"]
    out = tmp_path / "run"
    for name in ("policy.pt", "policy.onnx", "confusion_yaw.png", "confusion_pitch.png",
                 "history.csv", "metrics.json", "checkpoints/epoch_004.pt"):  # fmt: skip
        assert (out / name).is_file(), name
    _, meta = load_checkpoint(out / "policy.pt")
    assert meta.training["command"] == "uivnav test"
    assert meta.training["data"]["train_frames"] + meta.training["data"]["val_frames"] == 96
    assert meta.metrics["yaw_exact"] == m["yaw_exact"]
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["best_epoch"] == meta.metrics["epoch"]


def test_resume_ends_where_an_uninterrupted_run_ends(rule_dataset, tmp_path):
    train_policy(_cfg(rule_dataset, tmp_path / "a", epochs=2))
    train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=1))
    res = train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=2, resume=True))
    assert [h["epoch"] for h in res.history] == [1, 2]
    with pytest.raises(UivnavError, match="already holds a training run"):
        train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=2))
    with pytest.raises(UivnavError, match=r"other settings: flip=False \(now True\)"):
        train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=3, resume=True, flip=True))
    a = torch.load(tmp_path / "a/checkpoints/epoch_002.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "b/checkpoints/epoch_002.pt", weights_only=True)["state_dict"]
    for k in a:
        assert torch.allclose(a[k].float(), b[k].float(), atol=1e-6), k


def test_bad_train_configs(rule_dataset, tmp_path):
    with pytest.raises(UivnavError, match="'huge'"):
        _cfg(rule_dataset, tmp_path, profile="huge")
    with pytest.raises(UivnavError, match="nothing to resume"):
        train_policy(_cfg(rule_dataset, tmp_path / "empty", resume=True))
    with pytest.raises(UivnavError, match="epochs"):
        _cfg(rule_dataset, tmp_path, epochs=0)
