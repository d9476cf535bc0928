"""A plain install runs everything but training: no module outside training imports torch, the
main job flies without it, and a training command without it names the extra to install."""

import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

ROOT = Path(__file__).parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
# the modules that train or export nets: the only ones allowed to need torch at import
TRAINING = {
    "uivnav.parallel.ddp",
    "uivnav.perception.augment",
    "uivnav.perception.losses",
    "uivnav.perception.nets",
    "uivnav.perception.tensors",
    "uivnav.perception.train",
    "uivnav.policy.dagger",
    "uivnav.policy.data",
    "uivnav.policy.loss",
    "uivnav.policy.model",
    "uivnav.policy.train",
}
# run first in each child: torch, torchvision (and onnxscript) look uninstalled
NO_TORCH = textwrap.dedent(
    """
    import sys

    class NoTorch:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("torch", "torchvision", "onnxscript"):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    sys.meta_path.insert(0, NoTorch())
    """
)


def _without_torch(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter whose children (benchmark workers) lack torch too."""
    (tmp_path / "sitecustomize.py").write_text(NO_TORCH)
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=240
    )


def test_plain_dependencies_leave_training_to_the_train_extra():
    project = PYPROJECT["project"]
    names = {re.split(r"[=<>\[ ]", d)[0] for d in project["dependencies"]}
    assert not names & {"torch", "torchvision", "onnxscript"}
    train = {re.split(r"[=<>\[ ]", d)[0] for d in project["optional-dependencies"]["train"]}
    assert {"torch", "torchvision"} <= train
    assert project["license"] == "MIT" and (ROOT / "LICENSE").is_file()
    assert "setuptools>=77" in PYPROJECT["build-system"]["requires"]  # SPDX licence strings
    assert (ROOT / "CITATION.cff").is_file()


def test_every_plain_dependency_is_imported_by_the_code():
    imports = {
        "pyyaml": "yaml",
        "pillow": "PIL",
        "opencv-python-headless": "cv2",
        "pyserial": "serial",
        "bluerobotics-ping": "brping",
    }
    code = "\n".join(p.read_text() for p in (ROOT / "src").rglob("*.py"))
    for dep in PYPROJECT["project"]["dependencies"]:
        name = re.split(r"[=<>\[ ]", dep)[0]
        module = imports.get(name, name.replace("-", "_"))
        assert re.search(rf"^\s*(import|from) {module}\b", code, re.M), f"nothing imports {name}"


def test_only_the_training_modules_need_torch(tmp_path):
    code = textwrap.dedent(
        """
        import importlib, pkgutil, uivnav
        for m in pkgutil.walk_packages(uivnav.__path__, "uivnav."):
            try:
                importlib.import_module(m.name)
            except ModuleNotFoundError as exc:
                print(m.name, exc.name)
        """
    )
    res = _without_torch(code, tmp_path)
    assert res.returncode == 0, res.stderr
    failed = dict(line.split() for line in res.stdout.splitlines())
    # a module that trains or exports nets belongs in TRAINING; any other must import without
    # torch (make its torch import lazy, inside the function that trains)
    assert set(failed) - TRAINING == set()
    assert set(failed.values()) <= {"torch", "torchvision"}
    assert "uivnav.perception.train" in failed  # the check itself works


def test_a_training_command_without_torch_names_the_extra(tmp_path):
    code = "from uivnav.cli import main; raise SystemExit(main(['train-policy', '.']))"
    res = _without_torch(code, tmp_path)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("error: `uivnav train-policy`")
    assert "pip install 'uivnav[train]'" in res.stderr


def test_the_main_job_flies_without_torch(tmp_path):
    out = tmp_path / "survey"
    argv = ["survey", "--scenario", "pool", "--controller", "uivnav", "--budget-m", "3"]
    code = f"from uivnav.cli import main; raise SystemExit(main({[*argv, '--out', str(out)]!r}))"
    res = _without_torch(code, tmp_path)
    assert res.returncode == 0, res.stderr
    assert (out / "metrics.json").is_file() and (out / "trajectory.png").is_file()
