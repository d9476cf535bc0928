import math
import re
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch
from PIL import Image

from uivnav.errors import UivnavError
from uivnav.io.frames import read_frames
from uivnav.perception.dataset import (
    DatasetConfig,
    FrameDataset,
    make_dataset,
    survey_trajectory,
    write_ir,
)
from uivnav.perception.ir import segdepth
from uivnav.sim.world import OBSTACLE


def test_dataset_folder_format(tiny_dataset):
    df = pd.read_csv(tiny_dataset / "frames.csv")
    assert len(df) == 9 and list(df["frame_id"]) == list(range(9))
    assert df["world"].nunique() == 3 and (df["ooi"] == "oyster").all()
    assert {"x_m", "heading_deg", "pitch_deg", "altitude_m", "water", "water_beta_d_r"} <= set(
        df.columns
    )
    assert df["altitude_m"].between(0.3, 8.5).all() and df["pitch_deg"].abs().max() <= 15.0
    depth = Image.open(tiny_dataset / "depth" / "000000.png")
    assert depth.mode.startswith("I;16") and depth.size == (32, 24)
    assert Image.open(tiny_dataset / "seg" / "000000.png").mode == "L"
    ds = FrameDataset(tiny_dataset, task="seg")
    x, y = ds[0]
    assert x.shape == (3, 24, 32) and 0 <= float(x.min()) and float(x.max()) <= 1
    assert set(np.unique(y.numpy())) <= {0.0, 1.0}
    data = FrameDataset(tiny_dataset, task="depth").load()
    assert tuple(data.rgb.shape) == (9, 3, 24, 32) and data.target.dtype.is_floating_point
    assert float(data.target.max()) <= 20.0
    seg = np.stack([np.array(Image.open(tiny_dataset / "seg" / f"{i:06d}.png")) for i in range(9)])
    assert torch.equal(data.obstacle[:, 0], torch.from_numpy(seg == OBSTACLE))  # its loss weight


def test_same_seed_same_frames_and_resume(tmp_path, tiny_dataset, dataset_config):
    _cfg = dataset_config
    part = make_dataset(_cfg(tmp_path / "r", frames=1))
    assert len(pd.read_csv(part / "frames.csv")) == 3
    with open(part / "frames.csv", "a") as fh:
        fh.write("99,broken")  # a crash mid-append leaves a partial line
    make_dataset(_cfg(tmp_path / "r"))
    a = pd.read_csv(part / "frames.csv").sort_values(["site_index", "seed"]).reset_index(drop=True)
    b = pd.read_csv(tiny_dataset / "frames.csv").sort_values(["site_index", "seed"])
    b = b.reset_index(drop=True)
    pd.testing.assert_frame_equal(a.drop(columns="frame_id"), b.drop(columns="frame_id"))
    for ra, rb in zip(a.itertuples(), b.itertuples(), strict=True):
        name_a, name_b = f"{ra.frame_id:06d}.png", f"{rb.frame_id:06d}.png"
        for sub in ("rgb", "depth", "seg"):
            np.testing.assert_array_equal(
                np.asarray(Image.open(part / sub / name_a)),
                np.asarray(Image.open(tiny_dataset / sub / name_b)),
            )


def test_tanks_come_after_the_sites(tmp_path, tiny_dataset, dataset_config):
    root = make_dataset(dataset_config(tmp_path / "t", sites=1, tanks=1, frames=2))
    df = pd.read_csv(root / "frames.csv")
    assert list(df["world"]) == ["gen_s1_0000"] * 2 + ["tank_s1_0001"] * 2
    ref = pd.read_csv(tiny_dataset / "frames.csv")
    ref = ref[ref["site_index"] == 0].iloc[:2]  # adding tanks leaves the reef sites as they were
    for fa, fb in zip(df["frame_id"].iloc[:2], ref["frame_id"], strict=True):
        np.testing.assert_array_equal(
            np.asarray(Image.open(root / "rgb" / f"{fa:06d}.png")),
            np.asarray(Image.open(tiny_dataset / "rgb" / f"{fb:06d}.png")),
        )
    tank = df[df["world"] == "tank_s1_0001"]
    assert (tank["z_m"] > 0).all() and (tank["altitude_m"] >= 0.3).all()
    make_dataset(dataset_config(root, sites=1, tanks=2, frames=2))  # one more tank is appended
    assert list(pd.read_csv(root / "frames.csv")["world"].iloc[4:]) == ["tank_s1_0002"] * 2


def test_near_share_faces_obstacles_and_keeps_the_other_frames(tmp_path, dataset_config):
    base = make_dataset(dataset_config(tmp_path / "a", sites=1, tanks=1, frames=6))
    cfg = dataset_config(tmp_path / "b", sites=1, tanks=1, frames=6, near_share=0.5)
    near = make_dataset(cfg)
    a, b = read_frames(base), read_frames(near)
    moved = b["near_obstacle"] == 1
    assert 0 < moved.sum() < len(b) and "near_obstacle" not in a.columns
    pose = ["x_m", "y_m", "z_m", "heading_deg", "pitch_deg"]
    pd.testing.assert_frame_equal(a.loc[~moved, pose], b.loc[~moved, pose])  # the rest as before
    for fid in b.loc[moved, "frame_id"]:  # an obstacle fills part of the frame, close
        seg = np.asarray(Image.open(near / "seg" / f"{int(fid):06d}.png"))
        depth = np.asarray(Image.open(near / "depth" / f"{int(fid):06d}.png")) / 1000.0
        close = (seg == OBSTACLE) & (depth > 0) & (depth < 4.0)
        assert close.mean() > 0.05, fid
    again = make_dataset(replace(cfg, out=str(tmp_path / "c")))  # same seed, same frames
    pd.testing.assert_frame_equal(read_frames(again), b)
    with pytest.raises(UivnavError, match="near_share"):
        DatasetConfig(near_share=1.5)
    # a wider heading spread turns the near frames about the same poses (the obstacle beside
    # the vehicle, at the edge of the view); every other frame stays as it was
    wide = read_frames(make_dataset(replace(cfg, out=str(tmp_path / "d"), near_heading_sd_deg=70)))
    pd.testing.assert_frame_equal(wide.loc[~moved, pose], b.loc[~moved, pose])
    pd.testing.assert_frame_equal(wide.loc[moved, pose[:3]], b.loc[moved, pose[:3]])
    turned = np.abs(
        (wide.loc[moved, "heading_deg"] - b.loc[moved, "heading_deg"] + 180) % 360 - 180
    )
    assert (turned > 0).all()
    for bad in (-1.0, 91.0, math.nan, True):
        with pytest.raises(UivnavError, match="near_heading_sd_deg"):
            DatasetConfig(near_heading_sd_deg=bad)


def test_resume_refuses_another_run(tmp_path, tiny_dataset, dataset_config):
    import shutil

    root = tmp_path / "other"
    shutil.copytree(tiny_dataset, root)
    with pytest.raises(UivnavError, match="another run"):
        make_dataset(dataset_config(root, seed=2))
    with pytest.raises(UivnavError, match="another run"):
        make_dataset(dataset_config(root, ooi="rock"))
    make_dataset(dataset_config(root))  # same options: nothing left to do
    assert len(pd.read_csv(root / "frames.csv")) == 9


def test_a_rerun_extends_and_refuses_fewer_or_other_settings(tmp_path, tiny_dataset, capsys):
    """More sites or frames extend the folder; fewer, or other settings, are one line and
    leave it as it was; `uivnav dataset` says when nothing was left to render."""
    import shutil

    from uivnav.cli import main

    root = tmp_path / "d"
    shutil.copytree(tiny_dataset, root)
    before = (root / "frames.csv").read_bytes()

    def run(**changes: str) -> int:  # the tiny dataset's options, with ``changes``
        opts = {"seed": "1", "sites": "3", "frames": "3", "width": "32", "height": "24",
                "site_size": "12,9", **changes}  # fmt: skip
        argv = [x for k, v in opts.items() for x in (f"--{k.replace('_', '-')}", v)]
        return main(["dataset", "--out", str(root), "--no-progress", *argv])

    for changes, message in [
        ({"frames": "2"}, r"already holds more frames a site \(3\) than"),
        ({"sites": "2"}, r"already holds more sites than .*: nothing written"),
        ({"site_size": "12,10"}, r"site_size_m \[12.0, 9.0\] there, \[12.0, 10.0\] here"),
        ({"clearance_m": "2"}, r"another run: clearance_m 1.0 there, 2.0 here"),
    ]:
        assert run(**changes) == 2
        assert re.search(message, capsys.readouterr().err)
    assert (root / "frames.csv").read_bytes() == before
    assert run() == 0
    assert capsys.readouterr().out == f"{root} already holds these 9 frames: nothing rendered\n"
    assert run(sites="4") == 0
    assert capsys.readouterr().out == f"wrote {root} (3 frames rendered, 12 in all)\n"
    (root / "dataset.json").unlink()  # a folder of an older run: its rows are still checked
    assert run(sites="4", seed="2") == 2
    assert "another run" in capsys.readouterr().err and not (root / "dataset.json").exists()


def test_a_randomized_dataset_keeps_its_frames_a_site(tmp_path, dataset_config):
    """A randomized site's pillars are placed along all its frames: more frames would move them."""
    cfg = dataset_config(tmp_path / "r", sites=1, frames=1, randomize=True, randomize_share=1.0)
    make_dataset(cfg)
    with pytest.raises(UivnavError, match="another run: frames 1 there, 2 here"):
        make_dataset(replace(cfg, frames=2))


def test_bad_images_named(tmp_path, tiny_dataset):
    import shutil

    root = tmp_path / "bad"
    shutil.copytree(tiny_dataset, root)
    ds = FrameDataset(root)
    (root / "rgb" / "000001.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(UivnavError, match=r"rgb/000001\.png is corrupt"):
        ds.read(1)
    Image.new("RGB", (31, 24)).save(root / "rgb" / "000002.png")
    with pytest.raises(UivnavError, match=r"000002\.png is 31×24 px, expected 32×24"):
        ds.read(2)
    Image.new("L", (32, 24)).save(root / "depth" / "000003.png")
    with pytest.raises(UivnavError, match=r"depth image .*000003\.png .*16-bit"):
        ds.read(3)
    Image.fromarray(np.full((24, 32), 7, np.uint8)).save(root / "seg" / "000004.png")
    with pytest.raises(UivnavError, match=r"000004\.png holds class id 7"):
        ds.read(4)
    (root / "seg" / "000005.png").unlink()
    with pytest.raises(UivnavError, match=r"000005\.png does not exist"):
        ds.read(5)
    with pytest.raises(UivnavError, match="not a dataset folder"):
        FrameDataset(tmp_path)
    with pytest.raises(UivnavError, match="no frames with ooi 'rock'"):
        FrameDataset(tiny_dataset, ooi="rock")


def test_write_ir(tmp_path, tiny_dataset):
    import shutil

    root = tmp_path / "ir"
    shutil.copytree(tiny_dataset, root)
    write_ir(root, progress=False)
    _, depth, seg = FrameDataset(root).read(0)
    ir = np.asarray(Image.open(root / "ir" / "000000.png"))
    np.testing.assert_array_equal(ir, segdepth(depth, seg, 20.0))


def test_trajectory_stays_free(half_ooi_site, dataset_config):
    cfg = dataset_config("unused", altitude_m=(2.0, 4.0))
    poses = survey_trajectory(half_ooi_site, cfg, np.random.default_rng(0), 60)
    again = survey_trajectory(half_ooi_site, cfg, np.random.default_rng(0), 60)
    assert poses == again
    for p in poses:
        assert half_ooi_site.inside(p.x, p.y)
        assert half_ooi_site.class_at(p.x, p.y) != OBSTACLE
        dx, dy = max(14.0 - p.x, 0.0, p.x - 16.0), max(1.0 - p.y, 0.0, p.y - 3.0)
        assert np.hypot(dx, dy) >= 1.0  # 1 m clear of the obstacle block
        assert abs(np.degrees(p.pitch)) <= 15.0
        assert 0.3 <= p.z - half_ooi_site.surface_height(p.x, p.y) <= 4.0 + 1e-6


def test_bad_config():
    with pytest.raises(UivnavError, match="ooi"):
        DatasetConfig(ooi="coral")
    with pytest.raises(UivnavError, match="sites"):
        DatasetConfig(sites=0)
    with pytest.raises(UivnavError, match="tanks"):
        DatasetConfig(tanks=-1)
    for huge in ({"sites": 4_380_930}, {"frames": 2**31}, {"tanks": 10**6}):  # typos, not days
        with pytest.raises(UivnavError, match="100000"):
            DatasetConfig(**huge)
