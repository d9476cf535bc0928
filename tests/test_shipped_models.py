"""The trained defaults shipped in the package match their manifest."""

import json
from pathlib import Path

from uivnav.evaluate.reproduce import MODELS_DIR, sha256


def test_manifest_checksums_match_the_files():
    manifest = json.loads((MODELS_DIR / "manifest.json").read_text())
    assert manifest["sha256"], "the manifest lists no files"
    for name, digest in manifest["sha256"].items():
        assert sha256(MODELS_DIR / name) == digest, name
    files = {p.name for p in Path(MODELS_DIR).iterdir() if p.suffix == ".onnx"}
    assert files == set(manifest["sha256"])
    assert sum((MODELS_DIR / n).stat().st_size for n in files) < 25 * 2**20


def test_manifest_describes_how_the_models_were_made():
    manifest = json.loads((MODELS_DIR / "manifest.json").read_text())
    assert "uivnav reproduce" in manifest["command"]
    assert manifest["data_sizes"]["policy_labelled_frames"] > 0
    assert {"oyster", "rock"} <= set(manifest["perception"])
    assert "iou" in manifest["validation"]["seg_rock"]
