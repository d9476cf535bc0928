import json

import pytest
import torch

from uivnav.errors import UivnavError
from uivnav.policy.meta import DecisionRule
from uivnav.policy.model import load_checkpoint
from uivnav.policy.train import TrainConfig, train_policy

from .synth import write_rule_dataset


def _cfg(ds, out, **kw):
    base = dict(dataset=str(ds), out=str(out), profile="tiny", batch_size=16, progress=False)
    return TrainConfig(**(base | kw))


def test_tiny_training_learns_the_rule_above_chance(rule_dataset, tmp_path):
    # the rule's pitch labels are 3 classes apart and a 4-epoch posterior is still soft, so its
    # expected class falls between them: learning is scored on the most probable class
    argmax = DecisionRule("argmax", "argmax")
    cfg = _cfg(rule_dataset, tmp_path / "run", epochs=4, command="uivnav test", decision=argmax)
    res = train_policy(cfg)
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
    assert meta.decision == argmax and meta.training["decision"] == argmax.to_dict()
    assert meta.training["data"]["train_frames"] + meta.training["data"]["val_frames"] == 96
    assert meta.metrics["yaw_exact"] == m["yaw_exact"]
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["best_epoch"] == meta.metrics["epoch"]


def test_the_attitude_input_learns_what_the_ir_cannot_show(tmp_path):
    """Pitch labels that level a ±10° pitch the IR does not show: learnt from the attitude
    input; a policy without it is left at chance (two balanced classes)."""
    ds = write_rule_dataset(tmp_path / "ds", 160, seed=3, levelling=True)
    argmax = DecisionRule("argmax", "argmax")  # two labels 2 classes apart (see above)
    seen = train_policy(_cfg(ds, tmp_path / "with", epochs=12, decision=argmax)).metrics
    blind = _cfg(ds, tmp_path / "without", epochs=12, attitude=False, decision=argmax)
    blind = train_policy(blind).metrics
    assert seen["pitch_exact"] >= 0.9, seen
    assert blind["pitch_exact"] <= 0.75, blind
    model, meta = load_checkpoint(tmp_path / "with" / "policy.pt")
    assert (
        meta.config.attitude
        and not load_checkpoint(tmp_path / "without" / "policy.pt")[1].config.attitude
    )
    with pytest.raises(UivnavError, match="does not take the vehicle's pitch"):
        train_policy(_cfg(ds, tmp_path / "again", init=str(tmp_path / "without" / "policy.pt")))


def test_resume_ends_where_an_uninterrupted_run_ends(rule_dataset, tmp_path):
    train_policy(_cfg(rule_dataset, tmp_path / "a", epochs=2))
    train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=1))
    res = train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=2, resume=True))
    assert [h["epoch"] for h in res.history] == [1, 2]
    with pytest.raises(UivnavError, match="already holds a training run"):
        train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=2))
    with pytest.raises(UivnavError, match=r"other settings: flip=False \(now True\)"):
        train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=3, resume=True, flip=True))
    argmax = DecisionRule("argmax", "argmax")
    with pytest.raises(UivnavError, match="other settings: decision="):
        train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=3, resume=True, decision=argmax))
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


def test_fine_tuning_starts_from_an_exported_policy(rule_dataset, tmp_path):
    import numpy as np

    from uivnav.perception.finetune import calibrate_batchnorm
    from uivnav.policy.data import load_dataset
    from uivnav.policy.onnx_policy import PolicySession, policy_from_onnx

    first = train_policy(_cfg(rule_dataset, tmp_path / "a", epochs=2))
    onnx = tmp_path / "a" / "policy.onnx"
    model, meta = policy_from_onnx(onnx)  # its BatchNorms were folded into the convolutions
    ir = load_dataset(rule_dataset, meta.ir, progress=False).ir[:48]
    x = torch.from_numpy(ir)
    with torch.no_grad():
        yaw = model(x)[0].numpy()
    np.testing.assert_allclose(yaw, PolicySession(onnx).logits(ir)[0], atol=1e-4)

    def batch_statistics_logits(net):  # training mode's BatchNorm, without dropout
        net.train()
        for m in net.modules():
            if isinstance(m, torch.nn.Dropout):
                m.eval()
        with torch.no_grad():
            return net(x)[0].numpy()

    uncalibrated = np.abs(batch_statistics_logits(policy_from_onnx(onnx)[0]) - yaw).max()
    calibrate_batchnorm(model, [x])
    with torch.no_grad():
        np.testing.assert_allclose(model.eval()(x)[0].numpy(), yaw, atol=1e-4)  # unchanged
    calibrated = np.abs(batch_statistics_logits(model) - yaw).max()
    assert calibrated < 1e-3 < uncalibrated, (calibrated, uncalibrated)

    tuned = train_policy(_cfg(rule_dataset, tmp_path / "b", epochs=1, init=str(onnx)))
    _, tuned_meta = load_checkpoint(tuned.policy_path)
    assert tuned_meta.training["init"] == str(onnx)
    assert tuned.metrics["yaw_exact"] >= first.metrics["yaw_exact"] - 0.15
