import math

import numpy as np
import pytest
import torch

from uivnav.actions import ActionTable
from uivnav.errors import UivnavError
from uivnav.policy.loss import LossConfig, axis_loss, policy_loss, smooth_targets
from uivnav.policy.model import PolicyMeta


def test_smoothing_is_a_discretised_gaussian_over_neighbours():
    s = smooth_targets(torch.tensor([3]), sigma=0.6)[0].numpy()
    # by hand: w_k = exp(-(k-3)^2 / 0.72) → 1, 0.24935, 0.003866, 3.7e-6 (each side); sum 1.50645
    assert s[3] == pytest.approx(1 / 1.50645, abs=1e-4)  # 0.6638
    assert s[2] == s[4] == pytest.approx(0.24935 / 1.50645, abs=1e-4)  # 0.1655
    assert s[1] == pytest.approx(0.003866 / 1.50645, abs=1e-5)
    edge = smooth_targets(torch.tensor([0]), sigma=0.6)[0].numpy()
    assert edge.sum() == pytest.approx(1.0) and np.all(np.diff(edge) < 0)  # truncated, renormalised
    assert np.array_equal(smooth_targets(torch.tensor([5]), sigma=0.0)[0].numpy(), np.eye(7)[5])


def test_loss_equals_hand_computation_on_7_classes():
    z = np.array([0.3, -1.2, 2.0, 0.5, 0.0, -0.4, 1.1])
    target, lam, sigma = 2, 0.1, 0.6
    p = np.exp(z) / np.exp(z).sum()
    w = np.exp(-((np.arange(7) - target) ** 2) / (2 * sigma**2))
    s = w / w.sum()
    cce = -math.log(p[target])
    kl = float(np.sum(s * np.log(s / p)))
    expected = lam * cce + (1 - lam) * kl
    got = axis_loss(torch.tensor(z[None]), torch.tensor([target]), LossConfig(lam, sigma))
    assert float(got) == pytest.approx(expected, rel=1e-6)
    # no smoothing and uniform logits: both terms are log 7
    flat = axis_loss(torch.zeros(1, 7), torch.tensor([4]), LossConfig(0.1, 0.0))
    assert float(flat) == pytest.approx(math.log(7), rel=1e-6)


def test_axes_are_independent_terms_summed():
    g = torch.Generator().manual_seed(0)
    yl, pl = torch.randn(4, 7, generator=g), torch.randn(4, 7, generator=g)
    y, p = torch.tensor([0, 3, 6, 2]), torch.tensor([1, 1, 5, 3])
    cfg = LossConfig()
    total = policy_loss(yl, pl, y, p, cfg)
    assert float(total) == pytest.approx(float(axis_loss(yl, y, cfg) + axis_loss(pl, p, cfg)))
    pl2 = pl.clone().requires_grad_(True)
    policy_loss(yl * 5, pl2, y, p, cfg).backward()
    ref = pl.clone().requires_grad_(True)
    policy_loss(yl, ref, y, p, cfg).backward()
    assert torch.allclose(pl2.grad, ref.grad)  # pitch gradient does not depend on yaw logits


def _grad(logits: torch.Tensor, target: torch.Tensor, cfg: LossConfig) -> torch.Tensor:
    z = logits.clone().requires_grad_(True)
    axis_loss(z, target, cfg).backward()
    return z.grad


def test_gradient_is_zero_at_the_combined_target_and_kl_flat_at_smoothed():
    """What holds exactly: ∂L/∂z = p − (λ·y + (1−λ)·s) (batch mean)."""
    cfg = LossConfig(lam=0.1, sigma=0.6)
    t = torch.tensor([0, 3, 5])
    y = torch.eye(7)[t]
    s = smooth_targets(t, cfg.sigma)
    combined = cfg.lam * y + (1 - cfg.lam) * s
    assert torch.allclose(_grad(combined.log(), t, cfg), torch.zeros(3, 7), atol=1e-7)
    # at the smoothed target itself the KL term is 0 and flat; only λ·(s − y) remains
    at_s = _grad(s.log(), t, cfg)
    assert torch.allclose(at_s, cfg.lam * (s - y) / 3, atol=1e-7)
    assert not torch.allclose(at_s, torch.zeros(3, 7), atol=1e-4)
    kl_only = _grad(s.log(), t, LossConfig(lam=0.0, sigma=0.6))
    assert torch.allclose(kl_only, torch.zeros(3, 7), atol=1e-7)
    assert float(axis_loss(s.log(), t, LossConfig(lam=0.0, sigma=0.6))) == pytest.approx(
        0, abs=1e-6
    )


def test_class_angle_table_in_policy_metadata_matches_design_md():
    meta = PolicyMeta.from_dict(PolicyMeta(actions=ActionTable(5.0, 5.0)).to_dict())
    t = meta.actions
    assert meta.to_dict()["classes"]["yaw"] == [
        "15° R",
        "10° R",
        "5° R",
        "0°",
        "5° L",
        "10° L",
        "15° L",
    ]
    assert meta.to_dict()["classes"]["pitch"][0] == "15° up"
    for c in range(7):
        heading = t.yaw_change_rad(c)  # CCW; class 0 = 15° clockwise = −15°
        assert heading == pytest.approx(math.radians(-(3 - c) * 5))
        assert t.yaw_class_for(heading) == c
        assert t.pitch_change_rad(c) == pytest.approx(math.radians((3 - c) * 5))
        assert t.pitch_class_for(t.pitch_change_rad(c)) == c


def test_bad_loss_config():
    with pytest.raises(UivnavError, match="lam"):
        LossConfig(lam=1.5)
    with pytest.raises(UivnavError, match="sigma"):
        LossConfig(sigma=-1)
