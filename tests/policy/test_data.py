import numpy as np
import pytest
import torch
from PIL import Image

from uivnav.errors import UivnavError
from uivnav.label.labels import append_labels, make_label, make_retraction
from uivnav.perception.ir import segdepth
from uivnav.policy.data import flip_batch, frame_ir, load_dataset, split
from uivnav.policy.model import IRSpec

from .synth import rule_frame


def test_ir_comes_from_ir_folder_or_is_built_from_depth_and_seg(rule_dataset):
    data = load_dataset(rule_dataset, progress=False)
    assert data.ir.shape == (96, 24, 32, 3) and data.ir.dtype == np.uint8
    stored = np.asarray(Image.open(rule_dataset / "ir" / "000007.png"))
    assert np.array_equal(frame_ir(rule_dataset, "000007", IRSpec()), stored)
    depth = np.asarray(Image.open(rule_dataset / "depth" / "000001.png")).astype(np.float32) / 1000
    seg = np.asarray(Image.open(rule_dataset / "seg" / "000001.png"))
    built = frame_ir(rule_dataset, "000001", IRSpec("viridis", 10.0))
    assert np.array_equal(built, segdepth(depth, seg, 10.0, "viridis"))
    assert np.array_equal(data.ir[1], segdepth(depth, seg))


def test_labels_in_force_are_used_per_annotator(rule_dataset):
    path = rule_dataset / "labels.csv"
    append_labels(path, [make_label("000003", 0, 3, "expert", "rule")])  # relabel: latest wins
    append_labels(path, [make_label("000005", 6, 6, "human", "alice")])  # a second opinion
    append_labels(path, [make_retraction("000007", "rule")])  # undo
    with open(path, "a") as f:
        f.write("000009,9,3,human,bob,2025-01-01T00:00:00\n")  # unreadable: ignored, logged
    data = load_dataset(rule_dataset, progress=False)
    assert len(data) == 96  # 96 − 1 retracted + 1 from alice
    i3 = list(data.frame_ids).index("000003")
    assert data.yaw[i3] == 0 and "000007" not in data.frame_ids
    assert sorted(data.yaw[data.frame_ids == "000005"].tolist())[-1] == 6
    alice = load_dataset(rule_dataset, annotator="alice", progress=False)
    assert list(alice.frame_ids) == ["000005"]
    with pytest.raises(UivnavError, match="no labels in force by annotator 'carol'"):
        load_dataset(rule_dataset, annotator="carol", progress=False)


def test_numeric_ids_find_zero_padded_files(rule_dataset):
    # perception's `uivnav dataset` writes frame_id 12 as 000012.png
    append_labels(rule_dataset / "labels.csv", [make_label("12", 1, 4, "expert", "rule")])
    data = load_dataset(rule_dataset, progress=False)
    i = list(data.frame_ids).index("12")
    assert np.array_equal(data.ir[i], frame_ir(rule_dataset, "000012", IRSpec()))


def test_missing_frames_and_folders(tmp_path, rule_dataset):
    with pytest.raises(UivnavError, match="does not exist"):
        load_dataset(tmp_path / "nope")
    (rule_dataset / "depth" / "000002.png").unlink()
    with pytest.raises(UivnavError, match="'000002' has neither"):
        load_dataset(rule_dataset, progress=False)


def test_flip_mirrors_image_and_yaw_class():
    rng = np.random.default_rng(0)
    depth, seg, yaw, _ = rule_frame(rng, left=True, near=False)
    _, _, yaw_right, _ = rule_frame(rng, left=False, near=False)
    ir = torch.from_numpy(np.stack([segdepth(depth, seg)] * 2))
    yaws = torch.tensor([yaw, yaw])
    out, out_yaw = flip_batch(ir, yaws, torch.tensor([True, False]))
    assert np.array_equal(out[0].numpy(), np.fliplr(ir[0].numpy()))
    assert torch.equal(out[1], ir[1])
    # the mirrored frame has its OOI on the right, so its label is the rule's right turn
    assert out_yaw.tolist() == [yaw_right, yaw] == [1, 5]
    assert flip_batch(ir, torch.arange(2), torch.tensor([True, True]))[1].tolist() == [6, 5]


def test_split_holds_out_whole_worlds_and_is_seeded(rule_dataset):
    data = load_dataset(rule_dataset, progress=False)
    tr, va = split(data, 0.25, np.random.default_rng(3))
    assert set(data.groups[tr]).isdisjoint(data.groups[va])
    assert len(tr) + len(va) == 96 and len(va) > 0
    tr2, va2 = split(data, 0.25, np.random.default_rng(3))
    assert np.array_equal(va, va2)
