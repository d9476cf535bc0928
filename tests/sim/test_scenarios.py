import numpy as np
import pytest

from uivnav.sim.scenarios import OYSTER_SCENARIOS, SCENARIOS, generate_site, generate_tank, scenario
from uivnav.sim.world import OBSTACLE, OOI


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_presets_are_valid_sites(name):
    site = scenario(name)
    assert site.name == name
    assert site.ooi == ("rock" if name == "rock_reef" else "oyster")
    assert 0.08 < site.area_share(OOI) < 0.5
    assert (site.classes == OBSTACLE).any()
    # obstacles rise above the survey altitude (the paper assumes > 5 m for the reef sites)
    assert site.obstacle_height_m > site.start.altitude_m
    if name != "pool":
        assert site.obstacle_height_m > 5.0


def test_oyster_scenarios_are_the_papers_four():
    assert set(OYSTER_SCENARIOS) == {
        "grid_world",
        "e_shape",
        "disconnected_paths",
        "branching_corridor",
    }


def test_disconnected_paths_has_two_separate_groups():
    from scipy import ndimage

    site = scenario("disconnected_paths")
    labels, n = ndimage.label(site.classes == OOI)
    sizes = np.sort(np.bincount(labels.ravel())[1:])[::-1]
    assert sizes[1] > 0.3 * sizes[0]  # two large groups
    # a sand gap of several metres between them along the site's middle row
    row = site.classes[site.rows // 2]
    gap = np.diff(np.flatnonzero(row == OOI)).max() * site.resolution_m
    assert gap > 8.0


def test_pool_is_the_papers_tank():
    site = scenario("pool")
    assert site.width_m == pytest.approx(50 * 0.3048, abs=0.05)
    ooi = np.argwhere(site.classes == OOI)
    extent_x = (ooi[:, 1].max() - ooi[:, 1].min()) * site.resolution_m
    extent_y = (ooi[:, 0].max() - ooi[:, 0].min()) * site.resolution_m
    assert extent_x == pytest.approx(40 * 0.3048, rel=0.1)
    assert extent_y == pytest.approx(20 * 0.3048, rel=0.15)


def test_generator_is_seeded_and_varied():
    a = generate_site(np.random.default_rng(7))
    b = generate_site(np.random.default_rng(7))
    c = generate_site(np.random.default_rng(8))
    np.testing.assert_array_equal(a.classes, b.classes)
    np.testing.assert_array_equal(a.relief, b.relief)
    assert a.start == b.start and a.name == b.name
    assert not np.array_equal(a.classes, c.classes)


def test_generated_sites_have_reefs_gaps_and_valid_starts():
    shares = []
    for seed in range(12):
        site = generate_site(np.random.default_rng(seed), ooi="rock" if seed % 2 else "oyster")
        shares.append(site.area_share(OOI))
        assert site.class_at(site.start.x_m, site.start.y_m) != OBSTACLE
        assert site.relief.min() >= 0.0
    assert 0.05 < np.mean(shares) < 0.6
    assert np.std(shares) > 0.02


def test_generated_tanks_are_walled_seeded_and_startable():
    np.testing.assert_array_equal(
        generate_tank(np.random.default_rng(3)).classes,
        generate_tank(np.random.default_rng(3)).classes,
    )
    for seed in range(6):
        tank = generate_tank(np.random.default_rng(seed), resolution_m=(0.1, 0.25)[seed % 2])
        edge = np.concatenate(
            [tank.classes[0], tank.classes[-1], tank.classes[:, 0], tank.classes[:, -1]]
        )
        assert (edge == OBSTACLE).all()  # every way out of the site is a wall
        assert tank.obstacle_height_m == tank.water_depth_m  # nothing flies over the walls
        assert 12.0 <= tank.width_m <= 30.0 and 12.0 <= tank.height_m <= 30.0
        assert tank.area_share(OOI) > 0.0
        assert tank.class_at(tank.start.x_m, tank.start.y_m) != OBSTACLE
        assert 1.5 <= tank.start.altitude_m < tank.water_depth_m
