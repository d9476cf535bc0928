"""Scaling out: independent tasks on local processes or Ray (:mod:`.tasks`), data-parallel
training under ``torchrun`` (:mod:`.ddp`), what the CPU offers training (:mod:`.cpu`).
docs/scale-out.md says how to run them."""
