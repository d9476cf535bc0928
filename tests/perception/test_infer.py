import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper

from uivnav.errors import UivnavError
from uivnav.perception.dataset import FrameDataset
from uivnav.perception.infer import DepthSpec, Perception, SegSpec
from uivnav.perception.ir import segdepth
from uivnav.perception.nets import Checkpoint, build, preset, save_checkpoint
from uivnav.perception.onnx_io import export_checkpoint, export_onnx, read_metadata

H, W = 24, 32


def _nets(tmp_path, seed=0):
    paths = {}
    for kind in ("depth", "seg"):
        cfg = preset("tiny", kind, input_size=(H, W), max_depth_m=15.0)
        net = build(cfg, seed)
        net.train()
        with torch.no_grad():  # non-trivial BN statistics
            net(torch.rand(4, 3, H, W))
        net.eval()
        info = Checkpoint(cfg, ooi="oyster", cmap="viridis", metrics={"x": 1.0})
        paths[kind] = (net, save_checkpoint(tmp_path / f"{kind}.pt", net, info))
    return paths


def test_torch_and_onnx_agree(tmp_path):
    nets = _nets(tmp_path)
    x = torch.rand(3, 3, H, W)
    import onnxruntime as ort

    for kind, (net, ckpt) in nets.items():
        onnx_path = export_checkpoint(ckpt)
        sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
        got = sess.run(None, {"rgb": x.numpy()})[0]
        with torch.no_grad():
            ref = net(x).numpy()
        np.testing.assert_allclose(got, ref, atol=1e-4, rtol=0)
        meta = read_metadata(onnx_path)
        assert meta["kind"] == kind and meta["cmap"] == "viridis" and meta["metrics"] == {"x": 1.0}
        assert onnx.load(str(onnx_path)).opset_import[0].version >= 17


def test_perception_predict_and_sources_agree(tmp_path):
    nets = _nets(tmp_path)
    onnx_paths = {k: export_checkpoint(p) for k, (_, p) in nets.items()}
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    from_onnx = Perception.load(onnx_paths["depth"], onnx_paths["seg"], threads=1)
    from_pt = Perception.load(nets["depth"][1], nets["seg"][1], threads=1)
    d1, s1 = from_onnx.predict(rgb)
    d2, s2 = from_pt.predict(rgb)
    assert d1.dtype == np.float32 and d1.shape == (H, W) and s1.dtype == np.uint8
    np.testing.assert_array_equal(d1, d2)
    np.testing.assert_array_equal(s1, s2)
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255
    with torch.no_grad():
        ref_d = nets["depth"][0](x)[0, 0].numpy()
        ref_s = (nets["seg"][0](x)[0, 0] > 0).numpy()
    np.testing.assert_allclose(d1, ref_d, atol=1e-4)
    assert (s1 == ref_s).mean() > 0.99  # logits near 0 may flip within 1e-4
    assert from_onnx.max_depth_m == 15.0 and from_onnx.cmap == "viridis"
    assert from_onnx.source == "onnx" and from_onnx.ooi == "oyster"
    np.testing.assert_array_equal(from_onnx.predict_ir(rgb), segdepth(d1, s1, 15.0, "viridis"))
    # a frame of another size is resized in and out
    big = np.repeat(np.repeat(rgb, 2, 0), 2, 1)
    d3, s3 = from_onnx.predict(big)
    assert d3.shape == (2 * H, 2 * W) and s3.shape == (2 * H, 2 * W)


def test_obstacle_depth_net_is_read_apart_from_the_ir_depth(tmp_path):
    nets, other = _nets(tmp_path), _nets(tmp_path / "other", seed=1)
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    plain = Perception.load(nets["depth"][1], nets["seg"][1], threads=1)
    assert plain.predict_obstacle_depth(rgb) is None
    both = Perception.load(
        nets["depth"][1], nets["seg"][1], threads=1, obstacle_depth=other["depth"][1]
    )
    depth, _ = both.predict(rgb)
    np.testing.assert_array_equal(depth, plain.predict(rgb)[0])  # the IR's depth is unchanged
    near = both.predict_obstacle_depth(rgb)
    assert near.shape == (H, W) and near.dtype == np.float32
    ref = Perception.load(other["depth"][1], nets["seg"][1], threads=1).predict(rgb)[0]
    np.testing.assert_array_equal(near, ref)
    assert not np.array_equal(near, depth)
    assert both.describe()["obstacle_depth_model"].endswith("depth.pt")
    with pytest.raises(UivnavError, match="expected a 'depth'"):
        Perception.load(nets["depth"][1], nets["seg"][1], obstacle_depth=nets["seg"][1])
    user = _user_model(tmp_path / "user.onnx", [1, 3, H, W], [1, 1, H, W])
    with pytest.raises(UivnavError, match="must be one of ours"):
        Perception.load(nets["depth"][1], nets["seg"][1], obstacle_depth=user)


def test_wrong_kind_and_bad_frames(tmp_path):
    nets = _nets(tmp_path)
    with pytest.raises(UivnavError, match="expected a 'seg'"):
        Perception.load(nets["depth"][1], nets["depth"][1])
    onnx_depth = export_checkpoint(nets["depth"][1])
    with pytest.raises(UivnavError, match="expected a 'seg' model"):
        Perception.load(onnx_depth, onnx_depth)
    p = Perception.load(nets["depth"][1], nets["seg"][1], threads=1)
    for bad in (np.zeros((H, W), np.uint8), np.zeros((H, W, 3), np.float32)):
        with pytest.raises(UivnavError, match="uint8"):
            p.predict(bad)
    (tmp_path / "junk.onnx").write_bytes(b"junk")
    with pytest.raises(UivnavError, match="cannot load"):
        Perception.load(tmp_path / "junk.onnx", nets["seg"][1])


def _user_model(path, in_shape, out_shape, scale=1.0, two_channels=False):
    """A foreign ONNX model: output = mean over RGB × scale; with ``two_channels`` a second,
    constant 0.5 channel is appended (so argmax picks channel 0 where the mean exceeds 0.5)."""
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, in_shape)
    y = helper.make_tensor_value_info("out", TensorProto.FLOAT, out_shape)
    inits = [helper.make_tensor("s", TensorProto.FLOAT, [], [scale])]
    nodes = [
        helper.make_node("ReduceMean", ["image"], ["m"], axes=[1], keepdims=1),
        helper.make_node("Mul", ["m", "s"], ["ms" if two_channels else "out"]),
    ]
    if two_channels:
        inits += [helper.make_tensor("half", TensorProto.FLOAT, [], [0.5])]
        inits += [helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])]
        nodes += [
            helper.make_node("Mul", ["ms", "zero"], ["zeros"]),
            helper.make_node("Add", ["zeros", "half"], ["const"]),
            helper.make_node("Concat", ["ms", "const"], ["out"], axis=1),
        ]
    graph = helper.make_graph(nodes, "user", [x], [y], inits)
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return path


def test_user_onnx_contract(tmp_path):
    # depth: relative output (mean RGB) at a fixed 12×16 input, scaled by 10 → metres
    depth = _user_model(tmp_path / "d.onnx", [1, 3, 12, 16], [1, 1, 12, 16])
    seg = _user_model(tmp_path / "s.onnx", ["n", 3, "h", "w"], ["n", 2, "h", "w"],
                      two_channels=True)  # fmt: skip
    p = Perception.load(depth, seg, threads=1, depth_spec=DepthSpec("relative", 10.0),
                        seg_spec=SegSpec(ooi_channel=0))  # fmt: skip
    assert p.source == "user-onnx" and p.max_depth_m == 20.0
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:, W // 2 :] = 255
    d, s = p.predict(rgb)
    assert d.shape == (H, W)
    assert d[0, 0] == pytest.approx(0.0) and d[0, -1] == pytest.approx(10.0)
    np.testing.assert_array_equal(s[:, : W // 2 - 2], 0)
    np.testing.assert_array_equal(s[:, W // 2 + 2 :], 1)
    p2 = Perception.load(depth, seg, threads=1, depth_spec=DepthSpec("relative", 10.0),
                         seg_spec=SegSpec(ooi_channel=1))  # fmt: skip
    assert p2.predict(rgb)[1][0, -1] == 0
    with pytest.raises(UivnavError, match="only 2 channels"):
        Perception.load(depth, seg, threads=1, seg_spec=SegSpec(ooi_channel=5)).predict(rgb)
    with pytest.raises(UivnavError, match="needs a positive scale"):
        DepthSpec("relative")


@pytest.mark.parametrize("shape", [[1, 3, 12], [1, 1, 12, 16], [1, 4, 12, 16]])
def test_user_onnx_wrong_input_shape(tmp_path, shape):
    out = [1, 1, 12] if len(shape) == 3 else [1, 1, 12, 16]
    bad = _user_model(tmp_path / "bad.onnx", shape, out)
    good = _user_model(tmp_path / "good.onnx", [1, 3, 12, 16], [1, 1, 12, 16])
    with pytest.raises(UivnavError, match=r"expected float32 \(N, 3, H, W\)"):
        Perception.load(bad, good)


def test_ground_truth_source():
    p = Perception.ground_truth(max_depth_m=20.0)
    rgb = np.zeros((H, W, 3), np.uint8)
    depth = np.full((H, W), 5.0, np.float32)
    seg = np.zeros((H, W), np.uint8)
    seg[:4] = 1
    d, s = p.predict(rgb, (depth, seg))
    assert d is depth and s is seg
    assert p.needs_truth and p.source == "ground-truth"
    np.testing.assert_array_equal(p.predict_ir(rgb, (depth, seg)), segdepth(depth, seg))
    with pytest.raises(UivnavError, match="needs the frame"):
        p.predict(rgb)
    with pytest.raises(UivnavError, match="differ"):
        p.predict(rgb, (depth[:2], seg[:2]))


def test_export_onnx_is_atomic_and_deterministic(tmp_path):
    cfg = preset("tiny", "seg", input_size=(H, W))
    net = build(cfg, 2).eval()
    a = export_onnx(net, Checkpoint(cfg), tmp_path / "a.onnx")
    b = export_onnx(net, Checkpoint(cfg), tmp_path / "b.onnx")
    assert a.read_bytes() == b.read_bytes()
    assert not list(tmp_path.glob(".*.tmp"))


def test_evaluate_ground_truth_is_perfect(tiny_dataset):
    from uivnav.perception.infer import evaluate_perception

    res = evaluate_perception(Perception.ground_truth(), tiny_dataset, progress=False)
    assert res["frames"] == 9 and res["perception"]["source"] == "ground-truth"
    assert res["depth"]["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    assert res["depth"]["delta1"] == 1.0
    ds = FrameDataset(tiny_dataset)
    assert any((ds.read(i)[2] == 1).any() for i in range(len(ds)))  # the dataset shows OOI
    assert res["seg"]["iou_all"] == 1.0 and res["seg"]["f1_all"] == 1.0


def test_user_onnx_runtime_failure_is_an_error(tmp_path):
    depth = _user_model(tmp_path / "d.onnx", [2, 3, 12, 16], [2, 1, 12, 16])  # batch fixed at 2
    seg = _user_model(tmp_path / "s.onnx", [1, 3, 12, 16], [1, 1, 12, 16])
    p = Perception.load(depth, seg, threads=1)
    with pytest.raises(UivnavError, match=r"failed on a \[1, 3, 12, 16\] input"):
        p.predict(np.zeros((H, W, 3), np.uint8))
