"""Own footage: video/images → dataset folder, IR from the nets, labels, policy, fine-tuning."""

import json
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

import uivnav
from uivnav.cli import main
from uivnav.errors import UivnavError
from uivnav.perception.footage import crop_box

MODELS = Path(uivnav.__file__).parent / "models"  # the shipped nets
NETS = ["--depth-model", f"{MODELS}/depth.onnx", "--seg-model", f"{MODELS}/seg_oyster.onnx"]
SIZE = ["--width", "32", "--height", "24"]


def _video(path, n=6, size=(64, 36)):
    """Frames green in the middle 4:3 window, red in the 8 px side bands."""
    w, h = size
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    for _ in range(n):
        bgr = np.zeros((h, w, 3), np.uint8)
        bgr[:, :, 1] = 200
        bgr[:, :8] = bgr[:, -8:] = (0, 0, 220)
        out.write(bgr)
    out.release()
    return path


def _images(folder, n=6, size=(32, 24), masks=None):
    rng = np.random.default_rng(0)
    folder.mkdir()
    if masks is not None:
        masks.mkdir()
    for i in range(n):
        rgb = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
        if i % 2:
            Image.fromarray(rgb).save(folder / f"im{i}.jpg", quality=95)
        else:  # RGBA PNG: the alpha channel is dropped
            alpha = np.full((size[1], size[0], 1), 128, np.uint8)
            Image.fromarray(np.concatenate([rgb, alpha], 2)).save(folder / f"im{i}.png")
        if masks is not None:
            m = np.zeros((size[1], size[0]), np.uint8)
            m[: size[1] // 2] = 255
            Image.fromarray(m).save(masks / f"im{i}.png")
    return folder


def _left_clean(parent, name):
    """Nothing at ``parent/name`` and no temporary sibling left behind."""
    return not (parent / name).exists() and not list(parent.glob(f".{name}.*"))


def test_crop_box_is_the_largest_centred_window():
    assert crop_box(64, 36, 32, 24) == (8, 0, 56, 36)
    assert crop_box(30, 40, 4, 3) == (0, 9, 30, 31)
    assert crop_box(32, 24, 32, 24) == (0, 0, 32, 24)


def test_video_becomes_a_centre_cropped_dataset(tmp_path, capsys):
    out = tmp_path / "dive"
    argv = ["dataset", "--from-video", str(_video(tmp_path / "dive.avi")), "--out", str(out)]
    assert main([*argv, *SIZE, "--every", "2"]) == 0
    assert "3 frames" in capsys.readouterr().out
    rgb = np.asarray(Image.open(out / "rgb" / "000002.png"))
    assert rgb.shape == (24, 32, 3)
    assert rgb[..., 0].max() < 80 and rgb[..., 1].min() > 150  # the red side bands are cut off
    frames = (out / "frames.csv").read_text().splitlines()
    assert len(frames) == 4 and frames[1].startswith("0,dive_0000,")
    assert not (out / "depth").exists() and not (out / "seg").exists()


def test_undecodable_video_and_wrong_sizes_leave_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video at all")
    assert main(["dataset", "--from-video", str(bad), "--out", str(tmp_path / "a"), *SIZE]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot decode video") and err.count("\n") == 1
    assert _left_clean(tmp_path, "a")
    imgs = _images(tmp_path / "imgs", size=(40, 24))
    argv = ["dataset", "--from-images", str(imgs), "--out", str(tmp_path / "b"), *SIZE]
    assert main([*argv, "--resize", "refuse"]) == 2
    assert "40×24 px, not the camera's 32×24" in capsys.readouterr().err
    assert _left_clean(tmp_path, "b")
    assert main(argv) == 0  # the default: a centre crop


def test_masks_checked_for_size_and_values(tmp_path, capsys):
    imgs = _images(tmp_path / "imgs", masks=tmp_path / "masks")
    argv = ["dataset", "--from-images", str(imgs), "--masks", str(tmp_path / "masks"), *SIZE]
    assert main([*argv, "--out", str(tmp_path / "ok")]) == 0
    seg = np.asarray(Image.open(tmp_path / "ok" / "seg" / "000003.png"))
    assert set(np.unique(seg)) == {0, 1} and seg[:12].all()  # 0/255 → class ids 0/1
    Image.fromarray(np.full((24, 32), 7, np.uint8)).save(tmp_path / "masks" / "im3.png")
    assert main([*argv, "--out", str(tmp_path / "values")]) == 2
    assert "holds values [7]" in capsys.readouterr().err
    Image.fromarray(np.zeros((12, 16), np.uint8)).save(tmp_path / "masks" / "im3.png")
    assert main([*argv, "--out", str(tmp_path / "size")]) == 2
    assert "mask" in capsys.readouterr().err and _left_clean(tmp_path, "size")
    (tmp_path / "masks" / "im3.png").unlink()
    assert main([*argv, "--out", str(tmp_path / "missing")]) == 2
    assert "has no mask" in capsys.readouterr().err and _left_clean(tmp_path, "values")


def test_footage_ir_labels_policy_and_mask_scores(tmp_path, capsys):
    """The paper's real workflow on own footage: IR from the nets, labels, a policy."""
    from uivnav.label.server import LabelServerConfig, create_app
    from uivnav.policy.model import load_checkpoint
    from uivnav.policy.train import TrainConfig, train_policy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient

    imgs = _images(tmp_path / "imgs", n=10, masks=tmp_path / "masks")
    ds = tmp_path / "ds"
    argv = ["dataset", "--from-images", str(imgs), "--masks", str(tmp_path / "masks")]
    assert main([*argv, "--out", str(ds), *SIZE]) == 0
    assert main(["ir", "--dataset", str(ds)]) == 2  # no ground truth to build it from
    assert "no ground-truth depth/" in capsys.readouterr().err
    assert main(["ir", "--dataset", str(ds), *NETS]) == 0
    assert Image.open(ds / "ir" / "000009.png").size == (32, 24)
    client = TestClient(create_app(LabelServerConfig(ds, annotator="diver", port=0)))
    assert client.get("/api/state").json()["total"] == 10
    for i in range(10):
        body = {"frame_id": str(i), "yaw_class": i % 7, "pitch_class": 3}
        assert client.post("/api/label", json=body).status_code == 200
    cfg = TrainConfig(dataset=str(ds), out=str(tmp_path / "pol"), profile="tiny", epochs=1,
                      batch_size=4, progress=False)  # fmt: skip
    train_policy(cfg)
    _, meta = load_checkpoint(tmp_path / "pol" / "policy.pt")
    assert meta.training["data"]["train_frames"] + meta.training["data"]["val_frames"] == 10
    js = tmp_path / "eval.json"
    assert main(["perception-eval", "--data", str(ds), "--json", str(js), *NETS]) == 0
    res = json.loads(js.read_text())
    assert res["depth"] is None and res["obstacles"] is None and 0 <= res["seg"]["iou"] <= 1
    assert "no depth: OOI IoU" in capsys.readouterr().out


@pytest.mark.parametrize("lr, same", [(1e-12, True), (0.5, False)])
def test_train_seg_fine_tunes_the_shipped_net(tmp_path, lr, same):
    """With a vanishing learning rate the fine-tuned net is the shipped one (so its weights
    were loaded and its BatchNorm statistics kept); with a large one it moves."""
    from uivnav.perception.infer import OnnxModel

    imgs = _images(tmp_path / "imgs", n=10, size=(160, 120), masks=tmp_path / "masks")
    ds, out = tmp_path / "ds", tmp_path / "ft"
    argv = ["dataset", "--from-images", str(imgs), "--masks", str(tmp_path / "masks")]
    assert main([*argv, "--out", str(ds)]) == 0
    argv = ["train-seg", "--data", str(ds), "--out", str(out)]
    argv += ["--init", f"{MODELS}/seg_oyster.onnx"]
    argv += ["--epochs", "1", "--batch-size", "4", "--lr", str(lr), "--threads", "1"]
    assert main(argv) == 0
    rgb = np.asarray(Image.open(ds / "rgb" / "000000.png"))
    before = OnnxModel(f"{MODELS}/seg_oyster.onnx", "seg", 1).run(rgb)
    after = OnnxModel(out / "seg.onnx", "seg", 1).run(rgb)
    assert np.allclose(before, after, atol=1e-3) == same


def test_init_weights_round_trip_through_onnx(tmp_path):
    import torch

    from uivnav.perception.finetune import init_weights
    from uivnav.perception.nets import Checkpoint, UNet, build, preset
    from uivnav.perception.onnx_io import export_onnx

    cfg = preset("tiny", "depth", input_size=(24, 32), stem_stride=4)
    net = build(cfg, seed=3).train()
    with torch.no_grad():  # non-trivial BatchNorm statistics
        for _ in range(3):
            net(torch.rand(4, 3, 24, 32) * 0.5 + 0.3)
    net.eval()
    path = export_onnx(net, Checkpoint(cfg), tmp_path / "d.onnx")
    info, state = init_weights(path, "depth")
    back = UNet(info.config)
    back.load_state_dict(state)
    x = torch.rand(2, 3, 24, 32)
    with torch.no_grad():
        torch.testing.assert_close(back.eval()(x), net(x), atol=1e-4, rtol=1e-4)
    with pytest.raises(UivnavError, match="expected a 'seg' net"):
        init_weights(path, "seg")
