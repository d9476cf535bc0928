import json
from dataclasses import replace

import pandas as pd
import pytest

from uivnav.errors import UivnavError
from uivnav.io.frames import read_frames
from uivnav.label.frames import open_dataset
from uivnav.label.labels import label_table
from uivnav.policy import dagger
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
    with pytest.raises(UivnavError, match="goes with --depth-model"):
        DaggerConfig(dataset=str(tmp_path), obstacle_depth_model="o.onnx")


def test_nets_flights_load_the_obstacle_depth_net(tmp_path):
    from uivnav.perception.nets import Checkpoint, build, preset
    from uivnav.perception.onnx_io import export_onnx
    from uivnav.policy.dagger import _Flyer

    paths = {}
    for name, kind in (("depth", "depth"), ("seg", "seg"), ("obstacle", "depth")):
        cfg = preset("tiny", kind, input_size=(24, 32))
        paths[name] = str(export_onnx(build(cfg, 0), Checkpoint(cfg), tmp_path / f"{name}.onnx"))
    nets = {"controller": "nets", "depth_model": paths["depth"], "seg_model": paths["seg"]}
    plain = _Flyer(DaggerConfig(dataset=str(tmp_path), **nets))
    both = _Flyer(
        DaggerConfig(dataset=str(tmp_path), obstacle_depth_model=paths["obstacle"], **nets)
    )
    assert plain.perception.obstacle_depth_model is None
    assert both.perception.obstacle_depth_model.name == paths["obstacle"]


# --- DAgger with the seen IR and the confined-water teacher --------------------------------------


def _circling_collection(monkeypatch_probs=True, steps=40):
    """A DAgger collection flight over a seabed of OOI: the shipped policy on ground-truth IR
    with the survey memory, its yaw forced to the hardest left turn (a circle of 24 periods), so
    the second lap images the first lap's seabed again."""
    import numpy as np

    from uivnav.policy.controllers import NavigatorController, survey_memory
    from uivnav.policy.dagger import _Labelling
    from uivnav.policy.navigator import MODELS_DIR
    from uivnav.sim.camera import CameraConfig
    from uivnav.sim.rollout import fly
    from uivnav.sim.scenarios import Canvas
    from uivnav.sim.vehicle import VehicleConfig
    from uivnav.sim.world import StartPose

    c = Canvas(40.0, 40.0, 0.25)
    c.ooi = c.rect(0.0, 0.0, 40.0, 40.0)
    site = c.site("ooi_floor", "oyster", StartPose(20.0, 14.0, 0.0, 4.0))
    camera, vehicle = CameraConfig(), VehicleConfig()  # the policy's input size
    nav = NavigatorController.ground_truth_ir(MODELS_DIR / "policy.onnx")
    nav.navigator.memory = survey_memory(camera, vehicle)
    left = np.eye(7)[[6]], np.eye(7)[[3]]
    nav.navigator.policy.probs = lambda ir, pitch=None: left  # always 15° left, level
    nav.navigator.memory.config = replace(nav.navigator.memory.config, min_new_ooi_px=0)
    labelling = _Labelling(nav, camera, memory=True)
    run = fly(site, labelling, camera=camera, vehicle=vehicle, seed=0, record_frames=True,
              max_steps=steps)  # fmt: skip
    return site, camera, vehicle, run, labelling


def _grey_ooi(ir, seg):
    """OOI pixels drawn grey (r = g = b): the seen ones (the colormap has no grey)."""
    grey = (ir[..., 0] == ir[..., 1]) & (ir[..., 1] == ir[..., 2])
    return int((grey & (seg == 1)).sum())


def test_collected_frames_carry_seen_pixels_on_the_second_pass_and_train_as_flown(tmp_path):
    import numpy as np

    from uivnav.io.frames import read_frames
    from uivnav.io.layout import frame_file_name
    from uivnav.policy.dagger import append_run
    from uivnav.policy.data import frame_ir
    from uivnav.policy.model import IRSpec
    from uivnav.sim.optics import random_water

    site, camera, vehicle, run, labelling = _circling_collection()
    assert run.termination == "max_steps" and len(labelling.irs) == len(run.frames) == 40
    seen = [_grey_ooi(ir, f.seg) for ir, f in zip(labelling.irs, run.frames, strict=True)]
    assert sum(seen[:10]) == 0  # a first pass greys out nothing
    assert max(seen[26:]) > 100  # the second lap sees the first lap's seabed as seen
    assert labelling.teacher._memory.imaged_cells > 0  # the expert labels by new OOI too
    # stored as flown: the training IR of each frame is the pixels the policy saw
    water = random_water(np.random.default_rng(0))
    added = append_run(
        tmp_path, run, site, 0, water, camera, vehicle, labelling.labels, labelling.irs
    )
    ids = list(read_frames(tmp_path)["frame_id"].astype(str))
    assert added == len(ids) == 40
    spec = IRSpec()
    for j in (0, 30):
        np.testing.assert_array_equal(frame_ir(tmp_path, ids[j], spec), labelling.irs[j])
    labels = label_table(tmp_path)
    assert list(labels["yaw_class"]) == [a.yaw_class for a in labelling.labels]
    # stamped as the as-flown IR of these frames: the labelling GUI takes the folder
    from uivnav.io.layout import ir_folder_problem

    assert ir_folder_problem(tmp_path / "ir", ids) is None
    append_run(tmp_path, run, site, 0, water, camera, vehicle, labelling.labels, labelling.irs)
    ids = list(read_frames(tmp_path)["frame_id"].astype(str))
    assert ir_folder_problem(tmp_path / "ir", ids) is None  # a second run adds to it
    (tmp_path / "ir" / frame_file_name(ids[-1])).unlink()
    assert "lacks" in ir_folder_problem(tmp_path / "ir", ids)


def test_the_training_ir_without_a_memory_is_the_navigators(tmp_path):
    """A frame stored without ir/ trains on Algorithm 1 of its depth and seg: the IR the
    Navigator draws for it (up to the millimetre depth PNG's rounding)."""

    from uivnav.io.layout import frame_path, make_folders, write_frame
    from uivnav.policy.data import frame_ir

    site, camera, vehicle, run, labelling = _circling_collection(steps=3)
    frame = run.frames[0]
    write_frame(make_folders(tmp_path), 0, frame.rgb, frame.depth, frame.seg)
    assert not frame_path(tmp_path, "ir", "0").exists()
    nav = labelling.nav.navigator
    ir = frame_ir(tmp_path, "0", nav.ir_spec)
    assert (ir == labelling.irs[0]).all(axis=-1).mean() > 0.99


def test_the_same_seed_collects_the_same_dagger_data(tmp_path):
    import numpy as np

    from uivnav.policy.dagger import _flight
    from uivnav.policy.navigator import MODELS_DIR

    cfg = DaggerConfig(dataset=str(tmp_path), profile="tiny", steps=5, tanks=1, progress=False)
    for site in (0, 1):  # a reef, then a tank
        job = (cfg, MODELS_DIR / "policy.onnx", COLLECT_STREAM, 0, site, False)
        a, b = _flight(job), _flight(job)
        assert a[0].metrics == b[0].metrics and (a[0].poses == b[0].poses).all()
        assert a[6] == b[6] and len(a[6]) == len(a[0].frames) > 0  # the expert's labels
        assert len(a[7]) == len(a[0].frames)  # the flown (seen) IR, stored with the memory on
        assert all(np.array_equal(x, y) for x, y in zip(a[7], b[7], strict=True))


@pytest.mark.parametrize(
    "bad",
    [
        {"memory": "yes"},
        {"shield": 1},
        {"sonar": None},
        {"site_size_m": (float("nan"), 10.0)},
        {"site_size_m": (12.0, float("inf"))},
        {"site_size_m": (12.0,)},
        {"rounds": 1.5},
        {"tanks": True},
        {"steps": float("nan")},
        {"sites": 0},
    ],
)
def test_bad_dagger_values_are_rejected(tmp_path, bad):
    with pytest.raises(UivnavError, match=next(iter(bad))):
        DaggerConfig(dataset=str(tmp_path), **bad)


def test_the_kept_round_is_the_best_held_out_flight_without_a_collision():
    def row(ooi, collisions=0):
        return {"eval_ooi_fraction": ooi, "eval_collisions": collisions}

    rows = [row(0.49), row(0.43), row(0.42)]
    assert dagger.kept_round(rows, "best") == 0 and dagger.kept_round(rows, "last") == 2
    assert dagger.kept_round([row(0.6, 1), row(0.4), row(0.4)], "best") == 2  # tie: the later
    assert dagger.kept_round([row(0.6, 1), row(0.5, 2)], "best") == 1  # all collided: the last
    with pytest.raises(UivnavError, match="keep must be one of"):
        DaggerConfig(dataset="x", keep="first")
