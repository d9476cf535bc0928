"""The ``uivnav`` command (docs/cli.md): one module per pipeline stage, options generated from
the config dataclasses (:mod:`uivnav.cli.options`), the command list in :mod:`uivnav.cli.main`."""

from uivnav.cli.main import COMMANDS, main

__all__ = ["COMMANDS", "main"]
