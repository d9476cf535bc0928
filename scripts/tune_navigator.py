"""Fly `uivnav benchmark` with fields of the survey memory (``memory.FIELD=VALUE``) or of the
safety layer (``shield.FIELD=VALUE``) changed, on the sites and tanks they are tuned on (pass
``--first-site 12``: never the reported ones), in this process.

Usage: .venv/bin/python scripts/tune_navigator.py [memory.FIELD=VALUE | shield.FIELD=VALUE ...] \
           -- BENCHMARK OPTIONS
e.g.   .venv/bin/python scripts/tune_navigator.py memory.spiral_spacing_m=12 -- --generated 12 \
           --first-site 12 --methods uivnav --seeds 2 --budget-m 300 --out runs/tune/s12
"""

import os
import sys
from dataclasses import fields, replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

from uivnav.cli.main import main  # noqa: E402
from uivnav.perception import memory  # noqa: E402
from uivnav.policy import shield  # noqa: E402

CONFIGS = {"memory": memory.MemoryConfig, "shield": shield.ShieldConfig}


def _refuse(message: str) -> None:
    """One line on stderr and exit status 2, as the CLI does for bad input."""
    print(f"error: tune_navigator: {message}", file=sys.stderr)
    sys.exit(2)


def parse(pairs: list[str]) -> dict[str, dict]:
    """``{"memory": {field: value}, "shield": {...}}`` from ``memory.FIELD=VALUE`` pairs."""
    changes: dict[str, dict] = {name: {} for name in CONFIGS}
    for pair in pairs:
        key, _, value = pair.partition("=")
        owner, _, name = key.partition(".")
        config = CONFIGS.get(owner)
        scalars = (int, float)  # the fields a command line can set (not None, tuples, configs)
        settable = list(fields(config)) if config else []
        types = {f.name: type(f.default) for f in settable if type(f.default) in scalars}
        if name not in types:
            _refuse(f"no number field {key!r} (memory.FIELD or shield.FIELD)")
        try:
            changes[owner][name] = types[name](value)
        except ValueError:
            _refuse(f"{key} takes a {types[name].__name__}, got {value!r}")
    return changes


if __name__ == "__main__":
    split = sys.argv.index("--") if "--" in sys.argv else len(sys.argv)
    changes = parse(sys.argv[1:split])
    memory_init, shield_init = memory.SurveyMemory.__init__, shield.Shield.__init__

    def changed_memory(self, config=None, camera=None, actions=None):
        config = replace(config or memory.MemoryConfig(), **changes["memory"])
        memory_init(self, config, camera, actions)

    def changed_shield(self, config=None, vehicle=None):
        shield_init(self, replace(config or shield.ShieldConfig(), **changes["shield"]), vehicle)

    memory.SurveyMemory.__init__ = changed_memory
    shield.Shield.__init__ = changed_shield
    # one worker: the runs fly in this process, so the changes reach them
    sys.exit(main(["benchmark", *sys.argv[split + 1 :], "--workers", "1"]))
