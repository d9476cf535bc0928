"""The one exception type users see: the CLI prints its message on one line and exits non-zero.

Also the checks that many configs share, so that every stage words them the same way.
"""

import math
import numbers


class UivnavError(Exception):
    """A user-facing error (bad input, missing file, unsupported option).

    Raise it with a message that names the offending value; ``uivnav`` prints
    ``error: <message>`` and exits with status 2, never a traceback.
    """


MAX_BUDGET_M = 1e6
"""The longest distance budget taken (1000 km): a survey's, far past any battery."""


def require_budget(value: object) -> None:
    """A distance budget: a positive number of metres up to :data:`MAX_BUDGET_M`."""
    require_positive(value, "budget_m", "metres")
    if value > MAX_BUDGET_M:
        raise UivnavError(f"budget_m must be at most {MAX_BUDGET_M:g} m, got {value!r}")


def require_positive(value: object, what: str, unit: str | None = None) -> None:
    """Raise :class:`UivnavError` unless ``value`` is a finite number above 0 (not a bool).

    The message names ``what`` and quotes the value, with ``unit`` when given:
    ``budget_m must be a positive number of metres, got nan``.
    """
    if isinstance(value, bool) or not (
        isinstance(value, numbers.Real) and math.isfinite(value) and value > 0
    ):
        of = f" of {unit}" if unit else ""
        raise UivnavError(f"{what} must be a positive number{of}, got {value!r}")


SEED_MAX = 2**128 - 1  # numpy's generators take seeds 0..2**128-1
TORCH_SEED_MAX = 2**32 - 1  # a seed that also seeds torch: seed × 100003 + epoch fits its 64 bits


def require_seed(value: object, what: str = "seed", top: int = SEED_MAX) -> None:
    """Raise :class:`UivnavError` unless ``value`` is an integer seed in 0..``top`` (not a
    bool), before a run starts: numpy refuses a negative seed only where it is first used.

    ``seed must be an integer in 0..2**128-1, got -1``.
    """
    if isinstance(value, bool) or not (isinstance(value, numbers.Integral) and 0 <= value <= top):
        shown = f"2**{top.bit_length()}-1" if top & (top + 1) == 0 else str(top)
        raise UivnavError(f"{what} must be an integer in 0..{shown}, got {value!r}")
