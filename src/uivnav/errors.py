"""The one exception type users see: the CLI prints its message on one line and exits non-zero.

Also the check that many configs share, so that every stage words it the same way.
"""

import math
import numbers


class UivnavError(Exception):
    """A user-facing error (bad input, missing file, unsupported option).

    Raise it with a message that names the offending value; ``uivnav`` prints
    ``error: <message>`` and exits with status 2, never a traceback.
    """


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
