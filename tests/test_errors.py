"""require_positive and require_seed: the checks the configs share."""

import numpy as np
import pytest

from uivnav.errors import SEED_MAX, TORCH_SEED_MAX, UivnavError, require_positive, require_seed


@pytest.mark.parametrize("value", [1e-9, 2, 20.0, np.float32(0.5), np.int64(3)])
def test_a_finite_number_above_zero_passes(value):
    require_positive(value, "budget_m", "metres")


@pytest.mark.parametrize(
    "value, shown",
    [
        (0, "0"),
        (-1.5, "-1.5"),
        (float("nan"), "nan"),
        (float("inf"), "inf"),
        (True, "True"),  # a bool is not a number here
        ("5", "'5'"),
        (None, "None"),
    ],
)
def test_anything_else_is_refused_with_the_value_quoted(value, shown):
    with pytest.raises(UivnavError) as err:
        require_positive(value, "budget_m", "metres")
    assert str(err.value) == f"budget_m must be a positive number of metres, got {shown}"


def test_without_a_unit():
    with pytest.raises(UivnavError) as err:
        require_positive(0.0, "memory cell_m")
    assert str(err.value) == "memory cell_m must be a positive number, got 0.0"


@pytest.mark.parametrize("value", [0, 7, np.int64(3), SEED_MAX])
def test_a_seed_numpy_takes_passes(value):
    require_seed(value)
    np.random.default_rng(int(value))


@pytest.mark.parametrize(
    ("value", "top", "message"),
    [
        (-1, SEED_MAX, "seed must be an integer in 0..2**128-1, got -1"),
        (SEED_MAX + 1, SEED_MAX, f"seed must be an integer in 0..2**128-1, got {SEED_MAX + 1}"),
        (2**32, TORCH_SEED_MAX, "seed must be an integer in 0..2**32-1, got 4294967296"),
        (11, 10, "seed must be an integer in 0..10, got 11"),
        (True, SEED_MAX, "seed must be an integer in 0..2**128-1, got True"),
        (1.0, SEED_MAX, "seed must be an integer in 0..2**128-1, got 1.0"),
    ],
)
def test_a_seed_out_of_range_is_refused_with_the_range(value, top, message):
    with pytest.raises(UivnavError) as err:
        require_seed(value, top=top)
    assert str(err.value) == message
