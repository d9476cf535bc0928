"""The fuzz tests' one verdict: a call either returns, or raises a one-line UivnavError."""

from hypothesis import event

from uivnav.errors import UivnavError


def outcome(call, *args, **kwargs):
    """``call(*args, **kwargs)``, or None when it raised a one-line UivnavError (recorded as a
    hypothesis event either way, so ``--hypothesis-show-statistics`` counts both)."""
    try:
        result = call(*args, **kwargs)
    except UivnavError as exc:
        assert "\n" not in str(exc), str(exc)
        event("one-line error")
        return None
    event("valid result")
    return result
