import numpy as np
import pytest
import torch

from uivnav.errors import UivnavError
from uivnav.policy.model import (
    BACKBONES,
    IRSpec,
    PolicyConfig,
    PolicyMeta,
    PolicyNet,
    load_checkpoint,
    save_checkpoint,
)


@pytest.mark.parametrize("backbone", BACKBONES)
def test_every_backbone_gives_two_7_way_heads(backbone):
    model = PolicyNet(PolicyConfig(backbone=backbone, height=24, width=32)).eval()
    yaw, pitch = model(torch.zeros(2, 24, 32, 3, dtype=torch.uint8))
    assert yaw.shape == pitch.shape == (2, 7)


def test_normalisation_is_inside_the_model():
    model = PolicyNet(PolicyConfig(height=24, width=32, mean=(0.5, 0.2, 0.0), std=(0.5, 0.5, 1)))
    x = torch.tensor([255, 51, 0], dtype=torch.uint8).view(1, 1, 1, 3)
    normed = x.permute(0, 3, 1, 2).float() * model.scale + model.shift
    assert torch.allclose(normed.flatten(), torch.tensor([1.0, 0.0, 0.0]), atol=1e-6)


def test_save_load_same_predictions_and_metadata(tmp_path):
    torch.manual_seed(0)
    model = PolicyNet(PolicyConfig(backbone="mobilenet_v3_small", height=24, width=32)).eval()
    meta = PolicyMeta(model.config, IRSpec("viridis", 15.0), training={"command": "x"})
    save_checkpoint(tmp_path / "p.pt", model, meta)
    loaded, lmeta = load_checkpoint(tmp_path / "p.pt")
    x = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (3, 24, 32, 3), np.uint8))
    with torch.no_grad():
        for a, b in zip(model(x), loaded(x), strict=True):
            assert torch.equal(a, b)
    assert lmeta.config == model.config and lmeta.ir == IRSpec("viridis", 15.0)
    assert lmeta.training["command"] == "x"
    assert not (tmp_path / "p.pt.tmp").exists()


def test_non_policy_checkpoints_are_refused(tmp_path):
    torch.save({"state_dict": {}, "meta": {"kind": "uivnav-depth"}}, tmp_path / "depth.pt")
    with pytest.raises(UivnavError, match="not a UIVNav policy.*uivnav-depth"):
        load_checkpoint(tmp_path / "depth.pt")
    torch.save(torch.nn.Linear(2, 2).state_dict(), tmp_path / "plain.pt")
    with pytest.raises(UivnavError, match="not a UIVNav policy"):
        load_checkpoint(tmp_path / "plain.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(UivnavError, match="not a readable torch checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(UivnavError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_bad_config_values_are_named():
    with pytest.raises(UivnavError, match="'vgg16'"):
        PolicyConfig(backbone="vgg16")
    with pytest.raises(UivnavError, match="8×120"):
        PolicyConfig(width=8)
    for bad in (0, float("inf"), float("nan")):
        with pytest.raises(UivnavError, match="max_depth_m"):
            IRSpec(max_depth_m=bad)
