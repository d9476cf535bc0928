"""End-to-end smoke run of ``uivnav reproduce`` at the tiny profile: every stage, a benchmark."""

import json

import pandas as pd
import pytest

from uivnav.cli import main
from uivnav.evaluate.reproduce import FINE_TUNE_LR, ReproduceConfig, sha256
from uivnav.policy.model import load_checkpoint

PERCEPTION = ("data_oyster", "data_rock", "data_obstacle", "depth", "obstacle_depth",
              "seg_oyster", "seg_rock")  # fmt: skip
STAGES = (*PERCEPTION, "policy_data", "bc", "dagger", "models", "benchmark")


@pytest.mark.slow
def test_tiny_reproduce_runs_every_stage_and_resumes(tmp_path, capsys):
    out = tmp_path / "repro"
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--threads", "1"]) == 0
    for stage in STAGES:
        assert (out / stage / "stage.json").is_file(), stage
    manifest = json.loads((out / "models" / "manifest.json").read_text())
    for name, digest in manifest["sha256"].items():
        assert sha256(out / "models" / name) == digest
    assert manifest["perception"]["rock"]["seg"] == "seg_rock.onnx"
    assert manifest["data_sizes"]["depth_and_seg_oyster_frames"] == (2 + 1) * 6  # a tank too
    # the safety layer's own depth net, on the same sites with frames posed by obstacles
    assert manifest["perception"]["oyster"]["obstacle_depth"] == "obstacle_depth.onnx"
    assert manifest["data_sizes"]["obstacle_depth_frames"] == (2 + 1) * 6
    obstacle_train = json.loads((out / "obstacle_depth" / "stage.json").read_text())
    assert obstacle_train["params"]["depth_loss"] == "log-berhu"
    near = pd.read_csv(out / "data_obstacle" / "frames.csv")["near_obstacle"]
    assert near.sum() > 0
    depth_train = json.loads((out / "depth" / "stage.json").read_text())
    assert depth_train["params"]["perception_obstacle_weight"] == 2.0
    rows = pd.read_csv(out / "benchmark" / "results" / "metrics.csv")
    assert {"uivnav", "uivnav-gt-ir", "expert", "bcd", "bb"} <= set(rows["method"])
    assert set(rows["site"]) == {"e_shape", "rock_reef"}
    report = (out / "report.md").read_text()
    assert "DAgger" in report and "UIVNav benchmark" in report
    capsys.readouterr()
    # a second run finds every stage current and skips it
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--threads", "1"]) == 0
    assert capsys.readouterr().out.count("up to date, skipped") == len(STAGES)

    # the policy alone, on those nets: no perception stage runs, the nets are copied unchanged
    again = tmp_path / "policy_only"
    argv = ["reproduce", "--profile", "tiny", "--out", str(again), "--threads", "1",
            "--perception-from", str(out / "models")]  # fmt: skip
    assert main(argv) == 0
    assert {d.name for d in again.iterdir() if d.is_dir()} == set(STAGES) - set(PERCEPTION)
    kept = json.loads((again / "models" / "manifest.json").read_text())
    for name in ("depth.onnx", "seg_oyster.onnx", "seg_rock.onnx", "obstacle_depth.onnx"):
        assert kept["sha256"][name] == manifest["sha256"][name]
    assert kept["sha256"]["policy.onnx"] == sha256(again / "models" / "policy.onnx")
    assert kept["validation"]["depth"] == manifest["validation"]["depth"]
    assert kept["perception_from"]["command"] == manifest["command"]
    assert kept["data_sizes"]["seg_rock_frames"] == manifest["data_sizes"]["seg_rock_frames"]
    report = (again / "report.md").read_text()
    assert "perception nets kept from" in report and "**depth**" not in report
    # kept from a folder that kept them too: the manifest still names where they were trained;
    # and the policy fine-tuned from the first run's exported policy instead of from scratch
    chained = tmp_path / "chained"
    start = out / "models" / "policy.onnx"
    argv = [*argv[:4], str(chained), *argv[5:-1], str(again / "models"),
            "--policy-init", str(start)]  # fmt: skip
    assert main(argv) == 0
    chained_manifest = json.loads((chained / "models" / "manifest.json").read_text())
    assert chained_manifest["perception_from"] == kept["perception_from"]
    assert chained_manifest["policy_init"]["sha256"] == sha256(start)
    _, bc_meta = load_checkpoint(chained / "bc" / "policy.pt")
    assert bc_meta.training["init"] == str(start) and bc_meta.training["lr"] == FINE_TUNE_LR
    bc_stamp = json.loads((chained / "bc" / "stage.json").read_text())
    assert bc_stamp["params"]["init"] == sha256(start)
    assert "policy fine-tuned from" in (chained / "report.md").read_text()


def test_policy_init_must_be_a_policy_file(tmp_path):
    from uivnav.errors import UivnavError

    for bad in (tmp_path / "nowhere.onnx", tmp_path / "policy.txt"):
        bad.parent.mkdir(exist_ok=True)
        if bad.suffix == ".txt":
            bad.write_text("x")
        with pytest.raises(UivnavError, match="is not a policy file"):
            ReproduceConfig(policy_init=str(bad))
    assert main(["reproduce", "--policy-init", str(tmp_path / "nowhere.pt")]) == 2


def test_unknown_profile_is_refused():
    from uivnav.errors import UivnavError

    with pytest.raises(UivnavError, match="unknown profile"):
        ReproduceConfig(profile="huge")


def test_perception_from_must_be_a_models_folder(tmp_path):
    from uivnav.errors import UivnavError

    (tmp_path / "depth.onnx").write_bytes(b"")
    with pytest.raises(UivnavError, match="missing seg_oyster.onnx, seg_rock.onnx, manifest.json"):
        ReproduceConfig(perception_from=str(tmp_path))
    assert main(["reproduce", "--perception-from", str(tmp_path / "nowhere")]) == 2
    for name in ("seg_oyster.onnx", "seg_rock.onnx"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(UivnavError, match="cannot read .*manifest.json"):
        ReproduceConfig(perception_from=str(tmp_path))


def test_tanks_change_only_the_policy_stages(tmp_path):
    from uivnav.evaluate.reproduce import build_stages

    def params(**kw):
        cfg = ReproduceConfig(profile="tiny", out=str(tmp_path), **kw)
        return {s.name: s.params for s in build_stages(cfg)}

    plain, tanks = params(), params(tanks=True)
    assert plain["policy_data"]["tanks"] == plain["dagger"]["tanks"] == 0
    assert tanks["policy_data"]["tanks"] == tanks["dagger"]["tanks"] == 1
    changed = {name for name in plain if plain[name] != tanks[name]}
    assert changed == {"policy_data", "dagger"}  # later stages follow through their deps


def test_quick_dr_profile_carries_the_randomization_recipe(tmp_path):
    from dataclasses import replace

    from uivnav.evaluate.reproduce import PROFILES, Profile, build_stages

    def params(profile):
        cfg = ReproduceConfig(profile=profile, out=str(tmp_path))
        return {s.name: s.params for s in build_stages(cfg)}

    PROFILES["_default"] = Profile()  # the recipe of the runs made before the recipe fields
    try:
        plain, dr = params("_default"), params("quick_dr")
    finally:
        del PROFILES["_default"]
    assert "perception_randomize" not in plain["data_oyster"]  # stamps of older runs hold
    assert dr["data_oyster"]["perception_randomize"] is True
    assert dr["data_rock"]["perception_altitude_m"] == (1.2, 8.0)
    assert dr["depth"] == plain["depth"]  # the training recipe is the default one
    changed = {name for name in plain if plain[name] != dr[name]}
    assert changed == {"data_oyster", "data_rock", "data_obstacle"}  # nets follow their deps
    aug = replace(PROFILES["quick_dr"], perception_augment=True, perception_depth_loss="berhu+grad")
    PROFILES["_aug"] = aug
    try:
        stages = params("_aug")
    finally:
        del PROFILES["_aug"]
    assert stages["depth"]["perception_depth_loss"] == "berhu+grad"
    assert stages["seg_rock"]["perception_augment"] is True
    # quick: the shipped depth net's recipe, walled tanks in the oyster data and obstacle
    # pixels counted twice in the depth loss (the segmentation stamps keep the default)
    quick = params("quick")
    assert quick["data_oyster"]["perception_tanks"] == 16  # walls in view for the depth net
    assert "perception_near_share" not in quick["data_oyster"]  # measured, not the recipe
    assert quick["depth"]["perception_obstacle_weight"] == 2.0
    assert quick["data_rock"] == plain["data_rock"] and quick["seg_rock"] == plain["seg_rock"]
    assert "perception_obstacle_weight" not in quick["seg_oyster"]
    PROFILES["_near"] = replace(PROFILES["quick"], perception_near_share=0.25)
    try:
        near = params("_near")
    finally:
        del PROFILES["_near"]
    assert near["data_oyster"]["perception_near_share"] == 0.25  # the near-frames candidate
    assert near["data_rock"] == quick["data_rock"] and near["depth"] == quick["depth"]


def test_new_memory_settings_rerun_dagger_only(tmp_path, monkeypatch):
    from dataclasses import replace

    from uivnav.evaluate.reproduce import build_stages
    from uivnav.perception import memory

    def params():
        cfg = ReproduceConfig(profile="tiny", out=str(tmp_path))
        return {s.name: s.params for s in build_stages(cfg)}

    before = params()
    default = memory.MemoryConfig()
    monkeypatch.setattr(memory, "MemoryConfig", lambda: replace(default, resurvey_after=0))
    after = params()
    assert after["dagger"]["memory"]["resurvey_after"] == 0
    assert {name for name in before if before[name] != after[name]} == {"dagger"}
