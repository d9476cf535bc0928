import math

import pytest

from uivnav.actions import Action, ActionTable, mirror_yaw_class
from uivnav.errors import UivnavError


def test_class_to_angle_matches_design_md():
    t = ActionTable()
    # yaw class 0 = 15° clockwise (right) = heading (CCW) change of -15°
    assert t.yaw_change_rad(0) == pytest.approx(-math.radians(15))
    assert t.yaw_change_rad(3) == 0.0
    assert t.yaw_change_rad(6) == pytest.approx(math.radians(15))
    assert t.pitch_change_rad(0) == pytest.approx(math.radians(15))  # upward
    assert t.pitch_change_rad(6) == pytest.approx(-math.radians(15))
    assert t.yaw_labels()[0] == "15° R" and t.yaw_labels()[6] == "15° L"
    assert t.pitch_labels()[0] == "15° up"


@pytest.mark.parametrize("c", range(7))
def test_angle_to_class_inverts(c):
    t = ActionTable(yaw_delta_deg=4.0, pitch_delta_deg=6.0)
    assert t.yaw_class_for(t.yaw_change_rad(c)) == c
    assert t.pitch_class_for(t.pitch_change_rad(c)) == c


def test_mirror_and_validation():
    assert [mirror_yaw_class(c) for c in range(7)] == [6, 5, 4, 3, 2, 1, 0]
    with pytest.raises(UivnavError, match="outside 0..6"):
        Action(7, 3)
    with pytest.raises(UivnavError, match="yaw_delta_deg"):
        ActionTable(yaw_delta_deg=0)
