"""Localization-based baselines flown with the same vehicle and metrics as every method: the
BCD coverage lawnmower (:mod:`.bcd`), the Brownian-bridge random walk (:mod:`.brownian`), the
waypoint follower both fly with (:mod:`.follower`) and the transit planner BCD uses
(:mod:`.lattice`)."""
