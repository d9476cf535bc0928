import math

import pytest
import torch

from uivnav.perception.losses import berhu_loss, soft_jaccard_loss


def test_berhu_hand_computed():
    pred = torch.tensor([1.0, 2.0, 3.0, 13.0])
    target = torch.tensor([0.0, 2.0, 2.5, 3.0])
    # residuals 1, 0, .5, 10 → c = 0.2·10 = 2; |1|,|0|,|.5| ≤ c are L1; 10 → (100 + 4) / 4 = 26
    expected = (1.0 + 0.0 + 0.5 + 26.0) / 4
    assert berhu_loss(pred, target).item() == pytest.approx(expected)


def test_berhu_mask_and_gradient():
    pred = torch.tensor([1.0, 5.0, 0.0], requires_grad=True)
    target = torch.tensor([0.0, 0.0, 100.0])
    mask = torch.tensor([True, True, False])
    loss = berhu_loss(pred, target, mask)
    # residuals 1, 5 → c = 1; 1 ≤ c → 1; 5 → (25 + 1)/2 = 13
    assert loss.item() == pytest.approx(7.0)
    loss.backward()
    # d/dx: L1 part sign(1)=1, quadratic part x/c = 5; mean over 2; masked pixel gets 0
    assert pred.grad.tolist() == pytest.approx([0.5, 2.5, 0.0])


def test_berhu_zero_residual_is_zero():
    x = torch.ones(2, 1, 3, 3)
    assert berhu_loss(x, x).item() == 0.0


def test_soft_jaccard_hand_computed():
    logits = torch.tensor([0.0, math.log(3.0), -math.log(3.0), 0.0])  # p = .5, .75, .25, .5
    target = torch.tensor([1.0, 1.0, 0.0, 0.0])
    inter = 0.5 + 0.75
    union = (0.5 + 0.75 + 0.25 + 0.5) + 2.0 - inter
    assert soft_jaccard_loss(logits, target, smooth=0.0).item() == pytest.approx(1 - inter / union)
    assert soft_jaccard_loss(logits, target, smooth=1.0).item() == pytest.approx(
        1 - (inter + 1) / (union + 1)
    )


def test_soft_jaccard_perfect_and_wrong():
    target = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    assert soft_jaccard_loss(target * 40 - 20, target, 0.0).item() == pytest.approx(0.0, abs=1e-6)
    assert soft_jaccard_loss(20 - target * 40, target, 0.0).item() == pytest.approx(1.0, abs=1e-6)


def test_gradient_matching_is_zero_up_to_scale_and_shift():
    from uivnav.perception.losses import gradient_matching_loss

    g = torch.Generator().manual_seed(0)
    target = 1.0 + 9.0 * torch.rand(2, 1, 48, 64, generator=g)
    assert gradient_matching_loss(target, target).item() == pytest.approx(0.0, abs=1e-5)
    aligned = torch.stack([2.0 * target[0] + 1.0, 0.5 * target[1] - 0.2])
    assert gradient_matching_loss(aligned, target).item() == pytest.approx(0.0, abs=1e-4)
    mask = target < 6.0
    noisy = torch.where(mask, 3.0 * target, torch.zeros_like(target))  # off-mask ignored
    assert gradient_matching_loss(noisy, target, mask).item() == pytest.approx(0.0, abs=1e-4)
    pred = (target + torch.rand(target.shape, generator=g)).requires_grad_()
    loss = gradient_matching_loss(pred, target)
    assert loss.item() > 0.05
    loss.backward()
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0
    empty = torch.zeros_like(target, dtype=torch.bool)
    assert gradient_matching_loss(pred, target, empty).item() == 0.0


def test_depth_loss_config():
    from uivnav.errors import UivnavError
    from uivnav.perception.train import TrainConfig

    TrainConfig(depth_loss="berhu+grad", grad_weight=0.5)
    for bad in ({"depth_loss": "l2"}, {"grad_weight": math.nan}, {"grad_weight": -1.0},
                {"grad_weight": math.inf}):  # fmt: skip
        with pytest.raises(UivnavError):
            TrainConfig(**bad)
