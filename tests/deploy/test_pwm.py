import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uivnav.actions import HOLD, Action
from uivnav.deploy.pwm import (
    DOFS,
    PWM_HARD_MAX,
    PWM_HARD_MIN,
    PwmCommand,
    PwmConfig,
    action_to_pwm,
    commands_to_pwm,
    pwm_to_command,
)
from uivnav.errors import UivnavError

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
finite = st.floats(-1e6, 1e6, allow_nan=False)


def test_paper_law_per_dof():
    cfg = PwmConfig(alpha=2.0, gain_yaw=30.0, gain_pitch=20.0, gain_surge=50.0, surge_command=1.5)
    pwm = action_to_pwm(Action(0, 5), cfg)  # yaw 3 steps clockwise, pitch 2 steps down
    assert pwm.yaw == 1500 + 30 * 3 * 2
    assert pwm.pitch == 1500 + 20 * (-2) * 2
    assert pwm.surge == 1500 + 50 * 1.5 * 2
    assert pwm.heave == 1500


def test_hold_is_straight_and_surge_forward():
    pwm = action_to_pwm(HOLD, PwmConfig())
    assert (pwm.yaw, pwm.pitch, pwm.heave) == (1500, 1500, 1500)
    assert pwm.surge > 1500


def test_left_turn_is_below_neutral_and_up_is_above():
    pwm = action_to_pwm(Action(6, 0), PwmConfig())
    assert pwm.yaw < 1500  # class 6 = 15° left = counter-clockwise
    assert pwm.pitch > 1500  # class 0 = 15° up


def test_inverse_recovers_the_command():
    cfg = PwmConfig(alpha=0.5, gain_yaw=40.0)
    pwm = action_to_pwm(Action(1, 3), cfg)
    assert pwm_to_command(pwm.yaw, "yaw", cfg) == pytest.approx(2.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"pwm_min": 1000},
        {"pwm_max": 2000},
        {"pwm_min": 1600},
        {"alpha": 0.0},
        {"gain_yaw": math.nan},
        {"pwm_max": 1800.5},
    ],
)
def test_bad_configs_are_rejected(kwargs):
    with pytest.raises(UivnavError):
        PwmConfig(**kwargs)


def test_unknown_dof_is_an_error():
    with pytest.raises(UivnavError, match="roll"):
        commands_to_pwm({"roll": 1.0}, PwmConfig())


@settings(max_examples=300, deadline=None)
@given(
    commands=st.fixed_dictionaries({d: any_float for d in DOFS}),
    alpha=st.floats(1e-6, 1e6),
    gains=st.tuples(finite, finite, finite, finite),
    lo=st.integers(PWM_HARD_MIN, 1499),
    hi=st.integers(1501, PWM_HARD_MAX),
)
def test_pwm_never_leaves_the_clamp(commands, alpha, gains, lo, hi):
    cfg = PwmConfig(
        alpha=alpha,
        gain_pitch=gains[0],
        gain_yaw=gains[1],
        gain_surge=gains[2],
        gain_heave=gains[3],
        pwm_min=lo,
        pwm_max=hi,
    )
    pwm = commands_to_pwm(commands, cfg)
    for value in pwm.as_dict().values():
        assert isinstance(value, int)
        assert lo <= value <= hi
        assert PWM_HARD_MIN <= value <= PWM_HARD_MAX


@settings(max_examples=100, deadline=None)
@given(
    yaw=st.integers(0, 6),
    pitch=st.integers(0, 6),
    surge=finite,
    heave=finite,
    gain=finite,
)
def test_every_action_stays_in_range(yaw, pitch, surge, heave, gain):
    cfg = PwmConfig(
        gain_pitch=gain, gain_yaw=gain, surge_command=surge, heave_command=heave, gain_surge=gain
    )
    pwm = action_to_pwm(Action(yaw, pitch), cfg)
    assert all(1100 <= v <= 1900 for v in pwm.as_dict().values())


def test_neutral():
    assert PwmCommand.neutral().is_neutral
    assert not action_to_pwm(HOLD, PwmConfig()).is_neutral


def test_surge_command_scales_the_forward_channel():
    from uivnav.actions import STOP, Action
    from uivnav.deploy.pwm import PwmConfig, action_to_pwm

    cfg = PwmConfig(gain_surge=200.0, surge_command=1.0)
    assert action_to_pwm(Action(3, 3), cfg).surge == 1700
    assert action_to_pwm(Action(3, 3, 0.5), cfg).surge == 1600
    stopped = action_to_pwm(Action(0, 3, 0.0), cfg)
    assert stopped.surge == 1500 and stopped.yaw > 1500  # turning in place
    assert action_to_pwm(STOP, cfg).is_neutral
