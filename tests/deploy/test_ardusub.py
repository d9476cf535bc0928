"""ArduSub's pilot-input laws and the firmware law that realizes the policy's actions."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from uivnav.actions import HOLD, Action
from uivnav.deploy.ardusub import FRAME_HEAVY, ArduSubParams, FirmwareLaw
from uivnav.deploy.pwm import PwmConfig

P = ArduSubParams()


def test_the_yaw_law_is_a_rate_as_on_the_firmware():
    # ±100 µs past a dead zone of RC4_DZ × JS_GAIN_DEFAULT = 20 µs: 45 × 3.375 × 80/380 °/s,
    # the ±33 °/s measured on ArduSub
    assert P.yaw_rate_dps(1600) == pytest.approx(31.97, abs=0.01)
    assert P.yaw_rate_dps(1400) == pytest.approx(-31.97, abs=0.01)
    assert P.yaw_rate_dps(1520) == 0.0 and P.yaw_rate_dps(1500) == 0.0  # inside the dead zone
    assert P.yaw_rate_dps(2500) == P.yaw_rate_dps(1900)  # the stick's end


def test_lean_and_climb_laws():
    assert P.lean_deg(1600) == pytest.approx(45 * 70 / 370)  # RC1_DZ 30 unscaled, ANGLE_MAX 45°
    # the throttle past RC3_DZ: its middle 480 of 1000, ± THR_DZ × gain = 50 of dead band
    assert P.climb_mps(1500) == 0.0 and P.climb_mps(1535) == 0.0 and P.climb_mps(1540) > 0
    assert P.climb_mps(1900) == pytest.approx(0.5) and P.climb_mps(1100) == pytest.approx(-0.5)
    assert ArduSubParams(PILOT_SPEED_DN=20.0).climb_mps(1100) == pytest.approx(-0.2)


@given(st.floats(-30, 30).filter(lambda r: abs(r) > 0.5))
def test_the_inverse_laws_round_trip(rate):
    # to the nearest µs: 0.40 °/s of yaw rate, 0.12° of lean, 1.4 mm/s of climb a µs
    assert P.yaw_rate_dps(P.yaw_pwm(rate)) == pytest.approx(rate, abs=0.21)
    assert P.lean_deg(P.lean_pwm(rate)) == pytest.approx(rate, abs=0.07)
    climb = rate / 100
    assert P.climb_mps(P.climb_pwm(climb)) == pytest.approx(climb, abs=0.001)


def law(frame=1.0, **params):
    return FirmwareLaw(ArduSubParams(FRAME_CONFIG=frame, **params), PwmConfig())


def test_the_heading_controller_closes_on_the_reported_heading():
    fw = law()
    yaw = math.radians(90.0)
    first = fw.command(Action(2, 3), yaw, 2.0)  # 5° right (clockwise)
    assert first.yaw > 1500 and fw.target_heading == pytest.approx(math.radians(95.0))
    assert fw.update(math.radians(94.8)).yaw == 1500  # within the tolerance: ArduSub holds it
    assert fw.update(math.radians(97.0)).yaw < 1500  # past it: back
    fw.command(HOLD, math.radians(97.0), 2.0)
    assert fw.update(math.radians(97.0)).yaw == 1500  # straight: hold where it is now
    left = fw.command(Action(6, 3), math.radians(359.0), 2.0)  # 15° left across north
    assert left.yaw < 1500
    assert fw.update(math.radians(344.0)).yaw == 1500


def test_without_attitude_the_turn_is_spread_over_the_period():
    fw = law()
    pwm = fw.command(Action(2, 3), None, 2.0)
    assert P.yaw_rate_dps(pwm.yaw) == pytest.approx(2.5, abs=0.2)  # 5° in 2 s
    sped_up = law(SIM_SPEEDUP=5.0).command(Action(2, 3), None, 2.0)  # 2 wall s = 10 sim s
    assert P.yaw_rate_dps(sped_up.yaw) == pytest.approx(0.5, abs=0.2)


def test_pitch_by_frame():
    standard, heavy = law(), law(float(FRAME_HEAVY))
    for _ in range(2):
        s = standard.command(Action(3, 2), 0.0, 2.0)  # 5° up a period
        h = heavy.command(Action(3, 2), 0.0, 2.0)
    # the standard frame cannot pitch: its 10° flies as the climb it would give at 0.5 m/s
    assert s.pitch == 1500 and P.climb_mps(s.heave) == pytest.approx(
        0.5 * math.sin(math.radians(10.0)), abs=0.003
    )
    assert h.heave == 1500 and P.lean_deg(h.pitch) == pytest.approx(10.0, abs=0.15)
    for _ in range(10):
        h = heavy.command(Action(3, 0), 0.0, 2.0)  # 15° up a period, held at the limit
    assert heavy.pitch_deg == 30.0
    heavy.reset()
    assert heavy.pitch_deg == 0.0 and heavy.update(0.0).pitch == 1500


def test_the_clamp_holds():
    fw = FirmwareLaw(P, PwmConfig(pwm_min=1450, pwm_max=1550))
    pwm = fw.command(Action(0, 0), 0.0, 2.0)
    assert all(1450 <= v <= 1550 for v in pwm.as_dict().values())
