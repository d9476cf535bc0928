import json

import pandas as pd
import pytest

from uivnav.errors import UivnavError
from uivnav.io.frames import read_frames
from uivnav.label.frames import open_dataset
from uivnav.label.labels import label_table
from uivnav.policy.dagger import COLLECT_STREAM, EVAL_STREAM, DaggerConfig, _Flyer, run_dagger
from uivnav.policy.data import load_dataset
from uivnav.sim.world import OBSTACLE

from .synth import write_rule_dataset


def test_one_tiny_round_end_to_end(tmp_path):
    rule_dataset = write_rule_dataset(tmp_path / "ds", 32, seed=3)
    before = len(label_table(rule_dataset))
    cfg = DaggerConfig(
        dataset=str(rule_dataset), out=str(tmp_path / "dg"), rounds=1, profile="tiny",
        train={"batch_size": 16, "threads": 1}, progress=False, command="uivnav dagger test",
    )  # fmt: skip
    res = run_dagger(cfg)
    assert [r["round"] for r in res.rows] == [0, 1]
    added = res.rows[0]["frames_added"]
    assert 1 <= added <= cfg.steps and res.rows[1]["frames_added"] == 0
    for r in res.rows:
        assert 0.0 <= r["eval_ooi_fraction"] <= 1.0 + 1e-9 and r["eval_collisions"] >= 0
        assert r["eval_held_frames"] == 0  # ground-truth IR is always usable
    labels = label_table(rule_dataset)
    new = labels.iloc[before:]
    assert len(new) == added and set(new["source"]) == {"expert"}
    frames = pd.read_csv(rule_dataset / "frames.csv", dtype=str)
    assert set(new["frame_id"]) <= set(frames["frame_id"])
    assert frames["world"].iloc[-1].startswith("dagger_s0_r00_")
    # the aggregate is readable by the policy, label and perception readers alike
    assert len(load_dataset(rule_dataset, progress=False)) == before + added
    assert set(new["frame_id"]) <= set(open_dataset(rule_dataset, ("rgb", "ir")).frame_ids)
    assert len(read_frames(rule_dataset)) == len(frames)
    table = pd.read_csv(tmp_path / "dg" / "dagger.csv")
    assert list(table["round"]) == [0, 1] and "eval_ooi_fraction" in table
    assert json.loads((tmp_path / "dg" / "dagger.json").read_text())["config"]["rounds"] == 1
    assert res.policy_path == tmp_path / "dg" / "round_01" / "policy.pt"


def test_collection_flies_tanks_after_the_reefs(tmp_path):
    flyer = _Flyer(DaggerConfig(dataset=str(tmp_path), profile="tiny", sites=1, tanks=1))
    reef, _, _ = flyer.site(COLLECT_STREAM, 0, 0)
    tank, _, _ = flyer.site(COLLECT_STREAM, 0, 1)
    held_out, _, _ = flyer.site(EVAL_STREAM, 0, 1)  # evaluation sites stay reefs
    for site in (reef, tank, held_out):
        border = (
            site.classes[[0, -1], :].ravel().tolist() + site.classes[:, [0, -1]].ravel().tolist()
        )
        walled = all(c == OBSTACLE for c in border)
        assert walled == (site is tank), site.name
    assert tank.obstacle_height_m == tank.water_depth_m  # nothing flies over a tank wall


def test_bad_dagger_configs(tmp_path):
    with pytest.raises(UivnavError, match="controller"):
        DaggerConfig(dataset=str(tmp_path), controller="magic")
    with pytest.raises(UivnavError, match=r"\.pt policy"):
        DaggerConfig(dataset=str(tmp_path), policy="p.onnx")
    with pytest.raises(UivnavError, match="'init'"):
        DaggerConfig(dataset=str(tmp_path), train={"init": "x"})
    with pytest.raises(UivnavError, match="both"):
        DaggerConfig(dataset=str(tmp_path), depth_model="d.onnx")
    with pytest.raises(UivnavError, match="tanks"):
        DaggerConfig(dataset=str(tmp_path), tanks=-1)
