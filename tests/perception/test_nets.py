import pytest
import torch

from uivnav.errors import UivnavError
from uivnav.perception.nets import (
    Checkpoint,
    NetConfig,
    build,
    load_checkpoint,
    preset,
    save_checkpoint,
)


@pytest.mark.parametrize("name", ["tiny", "quick"])
@pytest.mark.parametrize("kind", ["depth", "seg"])
def test_output_shape_and_range(name, kind):
    net = build(preset(name, kind, input_size=(24, 32), max_depth_m=20.0)).eval()
    with torch.no_grad():
        out = net(torch.rand(2, 3, 24, 32))
    assert out.shape == (2, 1, 24, 32)
    if kind == "depth":
        assert float(out.min()) >= 0.0 and float(out.max()) <= 20.0


def test_odd_sizes_and_stride():
    cfg = NetConfig(kind="seg", widths=(4, 8, 16), stem_stride=4, convs=1, input_size=(30, 42))
    with torch.no_grad():
        assert build(cfg)(torch.rand(1, 3, 30, 42)).shape == (1, 1, 30, 42)


def test_same_seed_same_weights():
    a, b = build(preset("tiny", "depth"), seed=3), build(preset("tiny", "depth"), seed=3)
    c = build(preset("tiny", "depth"), seed=4)
    pa, pb, pc = (torch.cat([p.flatten() for p in m.parameters()]) for m in (a, b, c))
    assert torch.equal(pa, pb) and not torch.equal(pa, pc)


def test_checkpoint_round_trip(tmp_path):
    cfg = preset("tiny", "seg", input_size=(24, 32))
    net = build(cfg, seed=1)
    with torch.no_grad():  # make BN statistics non-trivial
        net.stem[1].running_mean.uniform_(-0.1, 0.1)
    net.eval()
    info = Checkpoint(cfg, ooi="rock", train={"command": "x", "epochs": 1}, metrics={"iou": 0.5})
    path = save_checkpoint(tmp_path / "seg.pt", net, info)
    loaded, meta = load_checkpoint(path, kind="seg")
    x = torch.rand(2, 3, 24, 32)
    with torch.no_grad():
        assert torch.equal(net(x), loaded(x))
    assert meta.config == cfg and meta.ooi == "rock" and meta.metrics == {"iou": 0.5}
    raw = torch.load(path, weights_only=True)
    assert raw["kind"] == "seg" and raw["normalisation"]["input"].startswith("float32 NCHW")
    assert raw["cmap"] == "plasma" and raw["train"]["command"] == "x"


def test_wrong_kind_and_bad_files(tmp_path):
    cfg = preset("tiny", "depth")
    path = save_checkpoint(tmp_path / "d.pt", build(cfg), Checkpoint(cfg))
    with pytest.raises(UivnavError, match="holds a 'depth' net, expected a 'seg'"):
        load_checkpoint(path, kind="seg")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(UivnavError, match="unreadable"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(UivnavError, match="not a UIVNav perception checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(UivnavError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


@pytest.mark.parametrize(
    "bad",
    [
        {"kind": "pose"},
        {"widths": ()},
        {"stem_stride": 3},
        {"convs": 0},
        {"input_size": (4, 32)},
        {"max_depth_m": 0},
    ],
)
def test_bad_config_rejected(bad):
    with pytest.raises(UivnavError):
        NetConfig(**bad)
