import numpy as np
import onnx
import pytest
import torch

from uivnav.errors import UivnavError
from uivnav.policy.model import IRSpec, PolicyConfig, PolicyMeta, PolicyNet
from uivnav.policy.onnx_policy import PolicySession, export_onnx


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    torch.set_num_threads(1)
    torch.manual_seed(1)
    model = PolicyNet(PolicyConfig(backbone="small_cnn", height=24, width=32)).eval()
    meta = PolicyMeta(model.config, IRSpec("viridis", 12.0), metrics={"yaw_exact": 0.5})
    path = export_onnx(model, meta, tmp_path_factory.mktemp("onnx") / "p.onnx")
    return model, path


def test_torch_and_onnx_agree_within_1e4(exported):
    model, path = exported
    ir = np.random.default_rng(0).integers(0, 256, (3, 24, 32, 3), np.uint8)
    with torch.no_grad():
        ty, tp = (t.numpy() for t in model(torch.from_numpy(ir)))
    oy, op = PolicySession(path).logits(ir)
    assert np.abs(ty - oy).max() < 1e-4 and np.abs(tp - op).max() < 1e-4


def test_saved_session_reloads_with_same_predictions_and_metadata(exported):
    _, path = exported
    a, b = PolicySession(path), PolicySession(path)
    ir = np.random.default_rng(1).integers(0, 256, (24, 32, 3), np.uint8)
    for x, y in zip(a.probs(ir), b.probs(ir), strict=True):
        assert np.array_equal(x, y) and x.shape == (1, 7)
        assert np.allclose(x.sum(1), 1.0)
    assert a.meta.ir == IRSpec("viridis", 12.0) and a.meta.metrics == {"yaw_exact": 0.5}
    assert a.input_size == (24, 32) and a.meta.actions.yaw_labels()[0] == "15° R"
    with pytest.raises(UivnavError, match=r"uint8 \(N, 24, 32, 3\)"):
        a.logits(ir.astype(np.float32))


def test_foreign_onnx_models_are_refused(tmp_path):
    x = onnx.helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1])
    y = onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1])
    graph = onnx.helper.make_graph([onnx.helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    onnx.save(onnx.helper.make_model(graph), str(tmp_path / "x.onnx"))
    with pytest.raises(UivnavError, match="without UIVNav policy metadata"):
        PolicySession(tmp_path / "x.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"junk")
    with pytest.raises(UivnavError, match="not a loadable ONNX model"):
        PolicySession(tmp_path / "junk.onnx")


def test_a_policy_that_takes_its_attitude_exports_and_reloads_the_pitch_input(tmp_path):
    torch.manual_seed(2)
    model = PolicyNet(PolicyConfig(height=24, width=32, attitude=True)).eval()
    with torch.no_grad():  # make the pitch matter visibly
        model.attitude[0].weight.mul_(20.0)
    path = export_onnx(model, PolicyMeta(model.config), tmp_path / "att.onnx")
    session = PolicySession(path)
    assert session.takes_attitude and session.meta.config.attitude
    ir = np.random.default_rng(0).integers(0, 256, (2, 24, 32, 3), np.uint8)
    pitch = np.array([0.2, -0.1], np.float32)
    with torch.no_grad():
        ty, tp = (t.numpy() for t in model(torch.from_numpy(ir), torch.from_numpy(pitch)))
    oy, op = session.logits(ir, pitch)
    assert np.abs(ty - oy).max() < 1e-4 and np.abs(tp - op).max() < 1e-4
    level = session.logits(ir)[1]
    assert np.allclose(level, session.logits(ir, 0.0)[1])  # unknown attitude: level
    assert np.abs(level - op).max() > 1e-3  # the pitch changes the pitch head's logits
    with pytest.raises(UivnavError, match="finite radians"):
        session.logits(ir, float("nan"))
    ir_only = PolicySession(export_onnx(PolicyNet(PolicyConfig(height=24, width=32)).eval(),
                                        PolicyMeta(PolicyConfig(height=24, width=32)),
                                        tmp_path / "ir.onnx"))  # fmt: skip
    assert not ir_only.takes_attitude
    assert np.array_equal(ir_only.logits(ir, 0.3)[0], ir_only.logits(ir)[0])  # ignored
