"""Two gloo processes (DistributedDataParallel on 127.0.0.1) against one: the same global batches
give the same loss curves and weights, for the depth, segmentation and policy nets; rank 0 alone
writes; a resumed two-process run ends where an uninterrupted one does."""

import importlib.util
import json
import os
import socket
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from uivnav.parallel.ddp import Dist
from uivnav.perception.nets import preset
from uivnav.perception.tensors import Tensors
from uivnav.perception.train import TrainConfig as NetTrain
from uivnav.perception.train import fit
from uivnav.policy.train import TrainConfig as PolicyTrain
from uivnav.policy.train import train_policy

# relative: float sums in another order, which Adam's steps amplify (see docs/scale-out.md)
TOL_NETS, TOL_POLICY = 1e-4, 1e-3


def _tensors(seed: int, n: int, task: str) -> Tensors:
    g = torch.Generator().manual_seed(seed)
    rgb = torch.randint(0, 256, (n, 3, 24, 32), dtype=torch.uint8, generator=g)
    depth = 1.0 + rgb[:, :1].float() / 40.0 + torch.rand(n, 1, 24, 32, generator=g)
    target = depth if task == "depth" else (rgb[:, 1:2] > 128).float()
    return Tensors(rgb, target, [f"s{i % 3}" for i in range(n)])


def _nets(out: Path) -> dict:
    """Two epochs of the tiny depth and seg nets, 20 frames in batches of 8 (the last one 4)."""
    curves = {}
    for task in ("depth", "seg"):
        cfg = NetTrain(task=task, out=str(out / task), preset="tiny", epochs=2, batch_size=8,
                       progress=False)  # fmt: skip
        net = preset("tiny", task, input_size=(24, 32), max_depth_m=20.0)
        res = fit(cfg, net, _tensors(1, 20, task), _tensors(2, 6, task))
        curves[task] = [h["train_loss"] for h in res.history]
    return curves


def _rank(rank: int, world: int, port: int, data: str, root: str) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))  # fmt: skip
    torch.set_num_threads(1)
    root = Path(root)
    curves = _nets(root / "ddp")
    train_policy(PolicyTrain(dataset=data, out=str(root / "ddp" / "policy"), profile="tiny",
                             epochs=2, batch_size=8, progress=False, threads=1))  # fmt: skip
    part = PolicyTrain(dataset=data, out=str(root / "ddp" / "resumed"), profile="tiny", epochs=1,
                       batch_size=8, progress=False, threads=1)  # fmt: skip
    train_policy(part)
    train_policy(replace(part, epochs=2, resume=True))
    if rank == 0:
        (root / "ddp_curves.json").write_text(json.dumps(curves))
    torch.distributed.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _policy_data(root: Path) -> Path:
    spec = importlib.util.spec_from_file_location(
        "policy_synth", Path(__file__).parents[1] / "policy" / "synth.py"
    )
    synth = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(synth)
    return synth.write_rule_dataset(root / "rule", 36, seed=5)


def _history(out: Path) -> list[dict]:
    import pandas as pd

    return pd.read_csv(out / "history.csv").to_dict("records")


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= TOL_NETS * max(abs(a), abs(b), 1e-3)


@pytest.mark.slow
def test_two_gloo_processes_match_one(tmp_path):
    data = _policy_data(tmp_path)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        one = _nets(tmp_path / "one")
        out = tmp_path / "one" / "policy"
        cfg = PolicyTrain(dataset=str(data), out=str(out), profile="tiny", epochs=2, batch_size=8,
                          progress=False)  # fmt: skip
        train_policy(cfg)
    finally:
        torch.set_num_threads(threads)
    mp.spawn(_rank, args=(2, _free_port(), str(data), str(tmp_path)), nprocs=2, join=True)
    two = json.loads((tmp_path / "ddp_curves.json").read_text())
    for task in ("depth", "seg"):
        assert len(two[task]) == 2 and all(
            _close(a, b) for a, b in zip(one[task], two[task], strict=True)
        ), (task, one[task], two[task])
        w1 = torch.load(tmp_path / "one" / task / f"{task}.pt", weights_only=True)["state_dict"]
        w2 = torch.load(tmp_path / "ddp" / task / f"{task}.pt", weights_only=True)["state_dict"]
        for k, v in w1.items():
            assert torch.allclose(v.float(), w2[k].float(), rtol=1e-3, atol=1e-5), (task, k)
    p1, p2, p3 = (_history(tmp_path / d / p) for d, p in
                  (("one", "policy"), ("ddp", "policy"), ("ddp", "resumed")))  # fmt: skip
    for key in ("train_loss", "val_loss", "yaw_exact", "pitch_exact"):
        assert np.allclose([r[key] for r in p1], [r[key] for r in p2], rtol=TOL_POLICY), key
        assert [r[key] for r in p2] == [r[key] for r in p3], key  # resumed == uninterrupted
    files = sorted(p.name for p in (tmp_path / "ddp" / "policy").iterdir())
    assert "policy.onnx" in files and not [f for f in files if f.endswith(".tmp")]


def test_one_process_keeps_the_plain_modules():
    ctx = Dist()
    model = torch.nn.Sequential(torch.nn.BatchNorm2d(3), torch.nn.Dropout(0.5))
    assert ctx.wrap(model) is model and type(model[0]) is torch.nn.BatchNorm2d
    assert list(ctx.batches(10, 4)) == [0, 4, 8] and ctx.share(3) == 1.0
    two = Dist(rank=1, world=2)
    assert list(two.batches(9, 4)) == [0, 4]  # a last batch of 1 < 2 processes is dropped
    assert list(two.batches(10, 4)) == [0, 4, 8]
    assert two.rows(torch.arange(5)).tolist() == [1, 3] and two.share(2) == 0.8
