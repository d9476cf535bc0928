"""The simulated forward echosounder: walls echo, grazing sand does not, seeded noise/dropouts."""

import math

import numpy as np
import pytest

from uivnav.errors import UivnavError
from uivnav.sim.sonar import Sonar, SonarConfig, beam_rays
from uivnav.sim.vehicle import Pose
from uivnav.sim.world import SiteMap, StartPose


def _walled(res=0.1):
    classes = np.zeros((200, 200), np.uint8)
    classes[:, 150:] = 2  # a wall from x = 15 m on
    return SiteMap("wall", classes, res, obstacle_height_m=8.0, start=StartPose(5.0, 10.0))


def test_beam_fills_the_cone():
    rays = beam_rays(30.0)
    angles = np.degrees(np.arccos(np.clip(rays[:, 0], -1, 1)))
    assert len(rays) == 19 and angles.max() == pytest.approx(15.0)
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0)


def test_wall_ahead_echoes_at_its_distance_and_sand_does_not():
    sonar = Sonar(_walled())
    assert sonar.true_range(Pose(10.0, 10.0, 2.0, 0.0)) == pytest.approx(5.0, abs=0.1)
    assert sonar.true_range(Pose(10.0, 10.0, 2.0, math.pi)) == math.inf  # flat sand, grazing
    down = sonar.true_range(Pose(5.0, 10.0, 2.0, math.pi, math.radians(-30)))
    assert 2.0 < down < 4.0  # pitched down: the seabed echoes


def test_readings_are_seeded_noisy_and_drop_out():
    site, pose = _walled(), Pose(10.0, 10.0, 2.0, 0.0)
    a = [Sonar(site, rng=np.random.default_rng(3)).measure(pose) for _ in range(2)]
    assert a[0] == a[1]
    s = Sonar(site, SonarConfig(dropout=0.3), np.random.default_rng(1))
    readings = [s.measure(pose) for _ in range(200)]
    valid = [r for r in readings if r is not None]
    assert 30 < readings.count(None) < 90
    assert all(abs(r - 5.0) < 0.3 for r in valid) and len(set(valid)) > 10
    assert Sonar(site, SonarConfig(max_m=4.0)).measure(pose) == math.inf  # beyond range


@pytest.mark.parametrize(
    "kw", [{"beam_deg": math.nan}, {"min_m": 5.0, "max_m": 4.0}, {"dropout": 1.5}, {"rate_hz": 0}]
)
def test_config_rejects_bad_values(kw):
    with pytest.raises(UivnavError, match="sonar"):
        SonarConfig(**kw)
