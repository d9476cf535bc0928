import pytest
import torch

from uivnav.errors import UivnavError
from uivnav.parallel.ddp import Dist
from uivnav.perception.nets import load_checkpoint, preset
from uivnav.perception.train import (
    DepthMetrics,
    SegMetrics,
    TrainConfig,
    _loss,
    fit,
    split_by_site,
)


def _cfg(tmp_path, task, **kw):
    base = dict(task=task, out=str(tmp_path), preset="tiny", batch_size=8, progress=False)
    return TrainConfig(**{**base, **kw})


@pytest.mark.parametrize("task", ["depth", "seg"])
def test_tiny_training_lowers_loss(tmp_path, task, synthetic):
    data = synthetic(32, task)
    val = synthetic(8, task, seed=1)
    net = preset("tiny", task, input_size=(24, 32), widths=(8, 16))
    res = fit(_cfg(tmp_path, task, epochs=6, lr=1e-2), net, data, val)
    losses = [h["train_loss"] for h in res.history]
    assert losses[-1] < 0.9 * losses[0]
    model, info = load_checkpoint(res.checkpoint, kind=task)
    assert info.train["epochs_done"] == 6 and info.train["n_train"] == 32
    assert set(info.metrics) >= ({"abs_rel", "rmse_m", "delta1"} if task == "depth" else {"iou"})
    lrs = [h["lr"] for h in res.history]
    assert lrs[0] == pytest.approx(1e-2) and lrs[-1] < lrs[0]  # decays


def test_resume_after_crash_keeps_finished_epochs(tmp_path, synthetic):
    data, val = synthetic(16, "depth"), synthetic(4, "depth", seed=1)
    net = preset("tiny", "depth", input_size=(24, 32))
    cfg = _cfg(tmp_path, "depth", epochs=3)

    def crash(epoch, record):
        if epoch == 1:
            raise RuntimeError("killed")

    with pytest.raises(RuntimeError, match="killed"):
        fit(cfg, net, data, val, callback=crash)
    _, info = load_checkpoint(tmp_path / "depth.pt")
    assert info.train["epochs_done"] == 1
    seen = []
    res = fit(cfg, net, data, val, callback=lambda e, r: seen.append(e))
    assert seen == [2, 3]
    assert [h["epoch"] for h in res.history] == [1, 2, 3]
    # the same as an uninterrupted run
    ref = fit(_cfg(tmp_path / "ref", "depth", epochs=3), net, data, val)
    a, _ = load_checkpoint(res.checkpoint)
    b, _ = load_checkpoint(ref.checkpoint)
    x = torch.rand(1, 3, 24, 32)
    with torch.no_grad():
        torch.testing.assert_close(a(x), b(x))


def test_resume_with_other_net_is_refused(tmp_path, synthetic):
    data, val = synthetic(8, "seg"), synthetic(4, "seg", seed=1)
    fit(_cfg(tmp_path, "seg", epochs=1), preset("tiny", "seg", input_size=(24, 32)), data, val)
    other = preset("tiny", "seg", input_size=(24, 32), widths=(4, 8, 16))
    with pytest.raises(UivnavError, match="--restart"):
        fit(_cfg(tmp_path, "seg", epochs=2), other, data, val)
    fit(_cfg(tmp_path, "seg", epochs=1, restart=True), other, data, val)
    with pytest.raises(UivnavError, match=r"another run \(seed 0 → 5\)"):
        fit(_cfg(tmp_path, "seg", epochs=2, seed=5), other, data, val)


def test_split_is_by_site():
    sites = ["a", "a", "b", "b", "c", "c", "d", "e"]
    train, val = split_by_site(sites, 0.4, seed=0)
    assert sorted(train + val) == list(range(8))
    assert not {sites[i] for i in train} & {sites[i] for i in val}
    assert len({sites[i] for i in val}) == 2
    with pytest.raises(UivnavError, match="2 sites"):
        split_by_site(["a", "a"], 0.2, 0)


def test_metrics_hand_computed():
    m = DepthMetrics(usable_range_m=10.0)
    m.add(torch.tensor([1.0, 2.5, 9.0, 3.0]), torch.tensor([1.0, 2.0, 15.0, 4.0]))  # 15 m ignored
    s = m.summary()
    assert s["abs_rel"] == pytest.approx((0 + 0.25 + 0.25) / 3)
    assert s["rmse_m"] == pytest.approx(((0 + 0.25 + 1) / 3) ** 0.5)
    assert s["delta1"] == pytest.approx(1 / 3)  # 2.5/2 = 1.25 and 4/3 are not < 1.25
    g = SegMetrics()
    g.add(torch.tensor([1.0, 1.0, -1.0, -1.0, 1.0]), torch.tensor([1.0, 0.0, 1.0, 0.0, 1.0]))
    s = g.summary()  # tp 2, fp 1, fn 1
    assert s["iou"] == pytest.approx(0.5) and s["f1"] == pytest.approx(4 / 6)


def test_bad_train_config():
    with pytest.raises(UivnavError, match="task"):
        TrainConfig(task="pose")
    with pytest.raises(UivnavError, match="lr_decay"):
        TrainConfig(lr_decay="linear")
    for bad in (0.5, float("nan"), 1000.0):
        with pytest.raises(UivnavError, match="obstacle_weight"):
            TrainConfig(obstacle_weight=bad)


@pytest.mark.parametrize("loss", ["berhu+grad", "log-berhu"])
def test_tiny_training_with_another_depth_loss(tmp_path, synthetic, loss):
    data, val = synthetic(16, "depth"), synthetic(8, "depth", seed=1)
    net = preset("tiny", "depth", input_size=(24, 32))
    res = fit(_cfg(tmp_path, "depth", epochs=2, depth_loss=loss), net, data, val)
    assert len(res.history) == 2 and all(
        torch.isfinite(torch.tensor(h["train_loss"])) for h in res.history
    )
    _, info = load_checkpoint(res.checkpoint, kind="depth")
    assert info.train["loss"] == loss


def test_log_berhu_counts_an_error_relative_to_the_true_range():
    cfg, single = TrainConfig(depth_loss="log-berhu"), Dist()
    near = torch.full((1, 1, 4, 4), 2.0)
    far = 5.0 * near
    loss_near = _loss("depth", near * 1.2, near, single, cfg)
    assert loss_near.item() > 0.1
    # 20 % too far costs the same at 2 m and at 10 m; in metres (berhu) the far one costs more
    assert _loss("depth", far * 1.2, far, single, cfg).item() == pytest.approx(loss_near.item())
    plain = TrainConfig()
    metres_far = _loss("depth", far * 1.2, far, single, plain)
    assert metres_far > _loss("depth", near * 1.2, near, single, plain)
    # pixels without a true depth (0) take no part
    holed = near.clone()
    holed[..., 0, 0] = 0.0
    pred = near * 1.2
    pred[..., 0, 0] = 19.0
    assert _loss("depth", pred, holed, single, cfg).item() == pytest.approx(loss_near.item())


def test_obstacle_weight_counts_obstacle_pixels_more():
    single = Dist()
    truth = torch.full((1, 1, 4, 4), 2.0)
    obstacle = torch.zeros_like(truth, dtype=torch.bool)
    obstacle[..., :, 0] = True  # a pillar: the first column, 4 of 16 pixels
    pred = truth.clone()
    pred[obstacle] = 4.0  # the pillar given the depth behind it
    plain = _loss("depth", pred, truth, single, TrainConfig(), obstacle)
    weighted = _loss("depth", pred, truth, single, TrainConfig(obstacle_weight=5.0), obstacle)
    # the same per-pixel losses, counted 5 : 1 → weighted mean 5·4 / (5·4 + 12) of the pillar's
    assert weighted.item() == pytest.approx(plain.item() * 16 / 4 * 20 / 32)
    # weight 1 is the plain mean; without an obstacle mask the weight changes nothing
    assert _loss("depth", pred, truth, single, TrainConfig(obstacle_weight=1.0), obstacle) == plain
    assert _loss("depth", pred, truth, single, TrainConfig(obstacle_weight=5.0)) == plain


def test_training_scores_obstacle_pixels(tmp_path, synthetic):
    data, val = synthetic(16, "depth"), synthetic(8, "depth", seed=1)
    for split in (data, val):  # the left quarter of every frame is an obstacle
        split.obstacle = torch.zeros_like(split.target, dtype=torch.bool)
        split.obstacle[..., :8] = True
    x, _, obstacle = data.batch(torch.arange(2), torch.tensor([True, False]))
    assert obstacle[0, 0, :, -8:].all() and not obstacle[0, 0, :, :-8].any()  # flipped too
    assert obstacle[1, 0, :, :8].all()
    net = preset("tiny", "depth", input_size=(24, 32))
    res = fit(_cfg(tmp_path, "depth", epochs=1, obstacle_weight=5.0), net, data, val)
    last = res.history[-1]
    assert 0.0 <= last["obstacle_too_far"] <= 1.0 and last["obstacle_abs_rel"] > 0
    _, info = load_checkpoint(res.checkpoint, kind="depth")
    assert info.train["config"]["obstacle_weight"] == 5.0
