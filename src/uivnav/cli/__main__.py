"""``python -m uivnav.cli …`` (e.g. under ``torchrun -m uivnav.cli train-policy …``)."""

import sys

from uivnav.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
