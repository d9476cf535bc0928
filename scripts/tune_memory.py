"""Fly `uivnav benchmark` with the survey memory's fields changed, on the sites the memory is
tuned on (pass ``--generated 12 --first-site 12``: never the reported ones), in this process.

Usage: .venv/bin/python scripts/tune_memory.py [FIELD=VALUE ...] -- BENCHMARK OPTIONS
e.g.   .venv/bin/python scripts/tune_memory.py spiral_spacing_m=12 -- --generated 12 \
           --first-site 12 --methods uivnav --seeds 2 --budget-m 300 --out runs/tune/s12
"""

import os
import sys
from dataclasses import fields, replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

from uivnav.cli.main import main  # noqa: E402
from uivnav.perception import memory  # noqa: E402

if __name__ == "__main__":
    split = sys.argv.index("--") if "--" in sys.argv else len(sys.argv)
    types = {f.name: type(f.default) for f in fields(memory.MemoryConfig)}
    changes = {}
    for pair in sys.argv[1:split]:
        key, value = pair.split("=", 1)
        changes[key] = types[key](value)
    init = memory.SurveyMemory.__init__

    def changed_init(self, config=None, camera=None, actions=None):
        init(self, replace(config or memory.MemoryConfig(), **changes), camera, actions)

    memory.SurveyMemory.__init__ = changed_init
    # one worker: the runs fly in this process, so the change reaches them
    sys.exit(main(["benchmark", *sys.argv[split + 1 :], "--workers", "1"]))
