"""Policy test fixtures: one torch thread, a tiny rule dataset."""

from pathlib import Path

import pytest
import torch

from .synth import write_rule_dataset


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture
def rule_dataset(tmp_path) -> Path:
    return write_rule_dataset(tmp_path / "ds", 96, seed=1, ir_every=7)
