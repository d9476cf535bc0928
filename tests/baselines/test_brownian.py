"""Brownian-bridge walk: bridge statistics, reproducibility, a naive walker's obstacle rule."""

import math

import numpy as np
import pytest

from uivnav.baselines.brownian import BBConfig, BrownianBridgeController, brownian_bridge
from uivnav.errors import UivnavError
from uivnav.sim.rollout import fly
from uivnav.sim.scenarios import Canvas
from uivnav.sim.world import StartPose


def test_bridge_starts_and_ends_at_its_endpoints():
    rng = np.random.default_rng(0)
    b = brownian_bridge((1.0, 2.0), (11.0, -3.0), 10.0, 20, 1.5, rng)
    assert b.shape == (21, 2)
    np.testing.assert_allclose(b[0], [1.0, 2.0])
    np.testing.assert_allclose(b[-1], [11.0, -3.0])


def test_bridge_statistics_over_many_seeds():
    a, target, duration, sigma, n = np.array([0.0, 0.0]), np.array([8.0, 4.0]), 16.0, 1.0, 8
    samples = np.stack(
        [
            brownian_bridge(a, target, duration, n, sigma, np.random.default_rng(s))
            for s in range(4000)
        ]
    )
    # the mean endpoint is the target, the mean midpoint the midpoint
    np.testing.assert_allclose(samples[:, -1].mean(axis=0), target)
    mid = samples[:, n // 2]
    sd_of_mean = sigma * math.sqrt(duration / 4) / math.sqrt(len(samples))
    np.testing.assert_allclose(mid.mean(axis=0), (a + target) / 2, atol=4 * sd_of_mean)
    # variance σ²·t(T−t)/T, here σ²·T/4 at the midpoint and σ²·3T/16 at a quarter
    np.testing.assert_allclose(mid.var(axis=0), sigma**2 * duration / 4, rtol=0.1)
    np.testing.assert_allclose(
        samples[:, n // 4].var(axis=0), sigma**2 * 3 * duration / 16, rtol=0.1
    )


def test_bad_bridge():
    with pytest.raises(UivnavError):
        brownian_bridge((0, 0), (1, 1), 0.0, 4, 1.0, np.random.default_rng(0))
    with pytest.raises(UivnavError):
        BBConfig(spacing_m=0.0)


def walk_site():
    c = Canvas(40.0, 30.0, 0.25)
    c.ooi = c.ellipse(20.0, 15.0, 8.0, 5.0)
    c.obstacle = c.disc(12.0, 22.0, 1.5) | c.disc(28.0, 8.0, 1.5)
    return c.site("walk", "oyster", StartPose(5.0, 15.0, 0.0, 5.0))


def test_reproducible_per_seed_and_different_across_seeds():
    site = walk_site()
    one = fly(site, BrownianBridgeController(), budget_m=60.0, seed=1)
    two = fly(site, BrownianBridgeController(), budget_m=60.0, seed=1)
    other = fly(site, BrownianBridgeController(), budget_m=60.0, seed=2)
    np.testing.assert_array_equal(one.poses, two.poses)
    assert one.metrics == two.metrics
    assert not np.array_equal(one.poses[:20], other.poses[:20])


def test_walks_to_the_budget_inside_the_site():
    site = walk_site()
    for seed in range(3):
        controller = BrownianBridgeController()
        run = fly(site, controller, budget_m=100.0, seed=seed)
        assert run.termination == "budget", (seed, run.termination)
        assert run.metrics["collisions"] == 0 and run.metrics["out_of_site"] == 0
        margin = controller.bb.obstacle_margin_m
        for target in controller.targets:  # targets are drawn clear of obstacles and the edge
            assert controller.clearance.at(*target) >= margin
            x0, y0, x1, y1 = controller.box
            assert x0 <= target[0] <= x1 and y0 <= target[1] <= y1
