"""A task that fails its first try: kept apart from the tests so that worker processes import
nothing heavy to unpickle it."""

from pathlib import Path


def flaky(item):
    """Fails its first try (a marker file remembers it), and every try for a negative value."""
    marker, value = item
    if value < 0:
        raise ValueError(f"negative value {value}")
    if not Path(marker).exists():
        Path(marker).write_text("tried once")
        raise RuntimeError("first try fails")
    return 2 * value
