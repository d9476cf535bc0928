"""Scaling out: independent tasks on local processes or Ray (:mod:`.tasks`), data-parallel
training under ``torchrun`` (:mod:`.ddp`). docs/scale-out.md says how to run them."""
