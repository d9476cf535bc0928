"""How soon could a lawnmower that knows the reef image 80 % of it? A reference for the
distance-to-80 % target, not a method: BCD's own planner, handed the true site (OOI included,
which no benchmark method is given), with its free region cut to the OOI's bounding box
(``bbox``) or to the OOI's own shape (``shape``), each grown by MARGIN metres.

Usage: .venv/bin/python scripts/oracle_bcd.py bbox|shape MARGIN -- BENCHMARK OPTIONS
e.g.   .venv/bin/python scripts/oracle_bcd.py shape 1 -- --scenario grid_world e_shape \\
           disconnected_paths branching_corridor --methods bcd --budget-m 300 \\
           --out runs/oracle/shape
The runs are labelled ``bcd`` in the output; they are the oracle's, never BCD's.
"""

import sys

from shapely.geometry import box

import uivnav.baselines.bcd as bcd
import uivnav.sim.rollout as rollout
from uivnav.cli.main import main
from uivnav.sim.world import OOI

if __name__ == "__main__":
    mode, margin = sys.argv[1], float(sys.argv[2])
    if mode not in ("bbox", "shape"):
        sys.exit("error: the mode is bbox or shape")
    whole_site = bcd.free_region

    def free_region(site, clearance_m):
        reef = bcd.class_region(site, OOI)
        cut = box(*reef.bounds) if mode == "bbox" else reef
        return whole_site(site, clearance_m).intersection(cut.buffer(margin))

    bcd.free_region = free_region
    rollout.prior_knowledge = lambda site: site  # the oracle is handed the OOI
    # one worker: the runs fly in this process, so the changes reach them
    sys.exit(main(["benchmark", *sys.argv[sys.argv.index("--") + 1 :], "--workers", "1"]))
