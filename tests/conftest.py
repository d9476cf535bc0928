"""Shared fixtures: tiny hand-built sites."""

import numpy as np
import pytest

from uivnav.sim.world import OBSTACLE, OOI, SiteMap, StartPose


@pytest.fixture
def half_ooi_site() -> SiteMap:
    """20 m × 10 m at 0.5 m: the northern half (y ≥ 5 m) is OOI, one obstacle block at x 14–16."""
    classes = np.zeros((20, 40), np.uint8)
    classes[:10, :] = OOI
    classes[14:18, 28:32] = OBSTACLE  # x 14–16 m, y 1–3 m
    return SiteMap("half", classes, 0.5, start=StartPose(2.0, 2.0, 0.0, 5.0))
