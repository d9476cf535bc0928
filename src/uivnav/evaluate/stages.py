"""Resumable pipeline stages: a stage whose outputs exist and match its inputs is skipped.

Each stage writes into its own folder and, last, a ``stage.json`` stamp holding the hash of its
parameters and of the stamps of the stages it depends on. Re-running with the same inputs skips
it. A stage interrupted with the same inputs (``stage.started`` holds their hash, no stamp yet)
runs again in the same folder, so stages that resume internally (training from its last
checkpoint) lose nothing; a folder left by other inputs is wiped first.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from uivnav.files import write_text


@dataclass
class Stage:
    """One step of a pipeline: ``run(folder)`` produces the outputs named by the stage."""

    name: str
    run: Callable[[Path], dict | None]
    params: dict = field(default_factory=dict)
    deps: tuple[str, ...] = ()


def _stamp_path(root: Path, name: str) -> Path:
    return root / name / "stage.json"


def _digest(stage: Stage, root: Path) -> str:
    upstream = {d: json.loads(_stamp_path(root, d).read_text())["digest"] for d in stage.deps}
    blob = json.dumps({"params": stage.params, "deps": upstream}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def is_current(stage: Stage, root: Path) -> bool:
    """Whether the stage's stamp exists and matches its present inputs."""
    stamp = _stamp_path(root, stage.name)
    if not stamp.is_file():
        return False
    return json.loads(stamp.read_text()).get("digest") == _digest(stage, root)


def run_stages(stages: list[Stage], root: Path, log: Callable[[str], None] = print) -> dict:
    """Run the stages in order (skipping current ones) under one progress bar."""
    root.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}
    bar = tqdm(stages, desc="reproduce", unit="stage", position=0)
    for stage in bar:
        bar.set_postfix_str(stage.name)
        folder = root / stage.name
        if is_current(stage, root):
            stamp = json.loads(_stamp_path(root, stage.name).read_text())
            results[stage.name] = stamp.get("result") or {}
            log(f"[{stage.name}] up to date, skipped")
            continue
        digest = _digest(stage, root)
        started = folder / "stage.started"
        if folder.exists() and (not started.is_file() or started.read_text() != digest):
            shutil.rmtree(folder)  # left over from other inputs: never resume on stale state
        folder.mkdir(parents=True, exist_ok=True)
        write_text(started, digest)  # an interrupted run with the same inputs resumes here
        t0 = time.time()
        result = stage.run(folder) or {}
        doc = {
            "stage": stage.name,
            "digest": digest,
            "params": stage.params,
            "seconds": round(time.time() - t0, 1),
            "result": result,
        }
        write_text(_stamp_path(root, stage.name), json.dumps(doc, indent=2, default=str))
        results[stage.name] = result
        log(f"[{stage.name}] done in {doc['seconds']} s")
    return results
