"""Every top-level module of uivnav sits in a layer of the import contract (pyproject.toml), so
`lint-imports` checks it: a new stage that is left out would escape the contract unnoticed."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_every_top_level_module_is_in_a_layer():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers")["layers"]
    listed = {name.strip() for layer in layers for name in layer.split("|")}
    src = ROOT / "src" / "uivnav"
    modules = {f"uivnav.{p.stem}" for p in src.glob("*.py") if p.stem != "__init__"}
    modules |= {f"uivnav.{p.parent.name}" for p in src.glob("*/__init__.py")}
    assert modules - listed == set()
    assert listed - modules == set()
