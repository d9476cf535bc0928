"""require_positive: the one "positive number" check the configs share."""

import numpy as np
import pytest

from uivnav.errors import UivnavError, require_positive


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
