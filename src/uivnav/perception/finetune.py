"""Starting weights for fine-tuning (``train-seg --init MODEL``): our ``.pt`` or ``.onnx`` nets.

The shipped nets are ONNX files (src/uivnav/models/), whose export folded every BatchNorm into
the convolution before it. :func:`init_weights` turns them back into a :class:`UNet` state
dict: the Conv nodes come in the order of the net's convolutions (stem, encoder, decoder,
head: the order of both the graph and the modules), each folded kernel and bias goes into its
convolution, and the BatchNorm after it becomes the identity plus that bias (weight 1, running
mean 0, running variance 1 − eps). The result computes what the ONNX model computes; training
from it must keep BatchNorm's running statistics frozen (:func:`freeze_batchnorm`), since
batch statistics of a few frames would replace the calibration the net was trained with.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError


def init_weights(path: str | Path, kind: str):
    """``(Checkpoint, state_dict)`` of our depth/seg net in ``path`` (``.pt`` or ``.onnx``)."""
    import torch

    from uivnav.perception.nets import Checkpoint, UNet, read_checkpoint

    path = Path(path)
    if path.suffix == ".pt":
        raw = read_checkpoint(path)
        if not isinstance(raw, dict) or "state_dict" not in raw:
            raise UivnavError(f"{path} is not a UIVNav perception checkpoint (no state_dict)")
        info = Checkpoint.from_metadata(raw, str(path))
        state = raw["state_dict"]
    elif path.suffix == ".onnx":
        info, state = _onnx_state(path)
    else:
        raise UivnavError(f"--init must be one of our .pt or .onnx nets, got {path}")
    if info.config.kind != kind:
        raise UivnavError(f"{path} holds a {info.config.kind!r} net, expected a {kind!r} net")
    model = UNet(info.config)
    try:
        model.load_state_dict({k: torch.as_tensor(v) for k, v in state.items()})
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise UivnavError(f"{path}: weights do not match its architecture ({first})") from None
    return info, model.state_dict()


def _onnx_state(path: Path):
    import onnx
    import torch
    from onnx import numpy_helper

    from uivnav.perception.nets import Checkpoint, UNet
    from uivnav.perception.onnx_io import META_KEY

    if not path.is_file():
        raise UivnavError(f"model {path} does not exist")
    try:
        proto = onnx.load(str(path))
    except Exception as exc:  # onnx raises DecodeError and others for a corrupt file
        raise UivnavError(f"{path} is not a readable ONNX model ({type(exc).__name__})") from None
    meta = {p.key: p.value for p in proto.metadata_props}.get(META_KEY)
    if meta is None:
        raise UivnavError(f"{path} is not a UIVNav net (no {META_KEY!r} metadata); cannot init")
    info = Checkpoint.from_metadata(json.loads(meta), str(path))
    model = UNet(info.config)
    state = model.state_dict()
    weights = {i.name: numpy_helper.to_array(i) for i in proto.graph.initializer}
    nodes = [n for n in proto.graph.node if n.op_type == "Conv"]
    convs = [(n, m) for n, m in model.named_modules() if isinstance(m, torch.nn.Conv2d)]
    if len(nodes) != len(convs):
        raise UivnavError(f"{path}: {len(nodes)} Conv nodes, its architecture has {len(convs)}")
    for node, (name, conv) in zip(nodes, convs, strict=True):
        w = weights.get(node.input[1])
        b = weights.get(node.input[2]) if len(node.input) > 2 else None
        if w is None or tuple(w.shape) != tuple(conv.weight.shape):
            raise UivnavError(f"{path}: Conv {node.name!r} does not match {name} of the net")
        bias = np.zeros(w.shape[0], np.float32) if b is None else b
        state[f"{name}.weight"] = torch.from_numpy(w.copy())
        if conv.bias is not None:
            state[f"{name}.bias"] = torch.from_numpy(bias.copy())
            continue
        bn = name.rsplit(".", 1)[0] + ".1"  # _block: conv, BatchNorm, ReLU
        eps = model.get_submodule(bn).eps
        state[f"{bn}.weight"] = torch.ones(w.shape[0])
        state[f"{bn}.bias"] = torch.from_numpy(bias.copy())
        state[f"{bn}.running_mean"] = torch.zeros(w.shape[0])
        state[f"{bn}.running_var"] = torch.full((w.shape[0],), 1.0 - eps)
    return info, state


def freeze_batchnorm(model) -> None:
    """Keep BatchNorm layers in eval mode (running statistics fixed) while the rest trains."""
    import torch

    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()
