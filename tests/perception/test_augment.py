"""Photometric camera-response augmentation of training batches."""

import pytest
import torch

from uivnav.cli import main
from uivnav.errors import UivnavError
from uivnav.perception.augment import CameraAugment, camera_response


def _x():
    return torch.rand(6, 3, 24, 32, generator=torch.Generator().manual_seed(0)) * 0.8 + 0.1


def test_seeded_in_range_and_drawn_per_image():
    a = camera_response(_x(), torch.Generator().manual_seed(1))
    b = camera_response(_x(), torch.Generator().manual_seed(1))
    c = camera_response(_x(), torch.Generator().manual_seed(2))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert a.shape == (6, 3, 24, 32) and a.min() >= 0 and a.max() <= 1
    means = (a / _x()).mean(dim=(2, 3))  # per-image, per-channel gain: white balance, exposure
    assert means.std(0).min() > 0.02 and means[:, 0].std() > 0.02


def test_zero_ranges_are_the_identity():
    none = CameraAugment(0, 0, 0, 0, 0, 0)
    torch.testing.assert_close(camera_response(_x(), torch.Generator(), none), _x())


def test_vignetting_darkens_the_corners_only():
    only = CameraAugment(0, 0, 0, 0.9, 0, 0)
    y = camera_response(torch.full((4, 3, 25, 33), 0.5), torch.Generator().manual_seed(0), only)
    assert torch.allclose(y[:, :, 12, 16], torch.tensor(0.5)) and (y[:, :, 0, 0] < 0.5).all()


def test_bad_ranges_rejected():
    for bad in ({"white_balance": 1.0}, {"noise": float("nan")}, {"gamma": float("inf")},
                {"blur_p": 2.0}):  # fmt: skip
        with pytest.raises(UivnavError):
            CameraAugment(**bad)


def test_train_with_augment_records_it(tmp_path, tiny_dataset):
    out = tmp_path / "run"
    argv = ["train-seg", "--data", str(tiny_dataset), "--out", str(out), "--preset", "tiny"]
    assert main([*argv, "--epochs", "1", "--batch-size", "4", "--threads", "1", "--augment"]) == 0
    raw = torch.load(out / "seg.pt", weights_only=True)
    assert raw["train"]["config"]["augment"] is True
    assert "--augment" in raw["train"]["command"]
