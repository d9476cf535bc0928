"""Starting weights for fine-tuning (``train-seg --init MODEL``, ``train-policy --init``): our
``.pt`` or ``.onnx`` nets.

The shipped nets are ONNX files (src/uivnav/models/), whose export folded every BatchNorm into
the convolution before it. :func:`unfolded_state` turns such a graph back into a state dict of
its torch module: the Conv nodes come in the order of the module's convolutions (the order of
both the graph and the modules), each folded kernel and bias goes into its convolution, and the
BatchNorm after it becomes the identity plus that bias (weight 1, running mean 0, running
variance 1 − eps); weights the export kept under their own names (linear layers) are copied.
The result computes what the ONNX model computes in eval mode. Training from it must either
keep BatchNorm's running statistics frozen (:func:`freeze_batchnorm`, the perception nets) or
first give each BatchNorm the statistics of its input on the training data
(:func:`calibrate_batchnorm`, the policy), since batch statistics would otherwise replace the
calibration the net was trained with.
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
    from uivnav.perception.nets import Checkpoint, UNet
    from uivnav.perception.onnx_io import META_KEY

    proto, meta = read_onnx(path, META_KEY)
    info = Checkpoint.from_metadata(meta, str(path))
    return info, unfolded_state(proto, UNet(info.config), path)


def read_onnx(path: Path, meta_key: str):
    """``(proto, metadata)`` of one of our ONNX nets: the graph and the JSON stored under
    ``meta_key`` of its ``metadata_props``; anything else is a one-line error."""
    import onnx

    if not path.is_file():
        raise UivnavError(f"model {path} does not exist")
    try:
        proto = onnx.load(str(path))
    except Exception as exc:  # onnx raises DecodeError and others for a corrupt file
        raise UivnavError(f"{path} is not a readable ONNX model ({type(exc).__name__})") from None
    meta = {p.key: p.value for p in proto.metadata_props}.get(meta_key)
    if meta is None:
        raise UivnavError(f"{path} is not a UIVNav net (no {meta_key!r} metadata); cannot init")
    return proto, json.loads(meta)


def unfolded_state(proto, model, path: Path) -> dict:
    """The state dict of ``model`` that computes what ``proto``, the BatchNorm-folded ONNX export
    of that architecture, computes; a graph that does not fit it is a one-line error."""
    import torch
    from onnx import numpy_helper

    state, filled = model.state_dict(), set()
    weights = {i.name: numpy_helper.to_array(i) for i in proto.graph.initializer}
    nodes = [n for n in proto.graph.node if n.op_type == "Conv"]
    modules = dict(model.named_modules())
    convs = [(n, m) for n, m in modules.items() if isinstance(m, torch.nn.Conv2d)]
    if len(nodes) != len(convs):
        raise UivnavError(f"{path}: {len(nodes)} Conv nodes, its architecture has {len(convs)}")
    for node, (name, conv) in zip(nodes, convs, strict=True):
        w = weights.get(node.input[1])
        b = weights.get(node.input[2]) if len(node.input) > 2 else None
        if w is None or tuple(w.shape) != tuple(conv.weight.shape):
            raise UivnavError(f"{path}: Conv {node.name!r} does not match {name} of the net")
        bias = np.zeros(w.shape[0], np.float32) if b is None else b
        state[f"{name}.weight"] = torch.from_numpy(w.copy())
        filled.add(f"{name}.weight")
        if conv.bias is not None:
            state[f"{name}.bias"] = torch.from_numpy(bias.copy())
            filled.add(f"{name}.bias")
            continue
        bn_name = name.rsplit(".", 1)[0] + ".1"  # conv, BatchNorm, ReLU blocks
        bn = modules.get(bn_name)
        if not isinstance(bn, torch.nn.BatchNorm2d):
            raise UivnavError(f"{path}: no BatchNorm after {name}; cannot unfold this net")
        state[f"{bn_name}.weight"] = torch.ones(w.shape[0])
        state[f"{bn_name}.bias"] = torch.from_numpy(bias.copy())
        state[f"{bn_name}.running_mean"] = torch.zeros(w.shape[0])
        state[f"{bn_name}.running_var"] = torch.full((w.shape[0],), 1.0 - bn.eps)
        filled |= {f"{bn_name}.{k}" for k in ("weight", "bias", "running_mean", "running_var")}
    for key, value in weights.items():  # kept under their names: linear layers
        if key in state and tuple(state[key].shape) == value.shape:
            state[key] = torch.from_numpy(value.copy())
            filled.add(key)
    missing = [k for k in state if k not in filled and not k.endswith("num_batches_tracked")]
    if missing:
        raise UivnavError(f"{path}: the graph holds no weights for {missing[0]} of the net")
    return state


def freeze_batchnorm(model) -> None:
    """Keep BatchNorm layers in eval mode (running statistics fixed) while the rest trains."""
    import torch

    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()


def calibrate_batchnorm(model, batches) -> None:
    """Give each BatchNorm of ``model`` the mean and variance of its input over ``batches``
    (inputs of ``model``), with the weight and bias that keep its eval-mode output unchanged, so
    that training mode, which normalises by each batch's statistics, starts from (nearly) the
    function the model computed before (for an unfolded ONNX net: the ONNX model's)."""
    import torch

    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    moments = {m: [0.0, 0.0, 0] for m in bns}  # Σz, Σz², count per channel

    def record(module, inputs, _output):
        z = inputs[0].detach().double().transpose(0, 1).flatten(1)
        acc = moments[module]
        acc[0], acc[1], acc[2] = acc[0] + z.sum(1), acc[1] + (z * z).sum(1), acc[2] + z.shape[1]

    hooks = [m.register_forward_hook(record) for m in bns]
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for x in batches:
                model(x)
    finally:
        for h in hooks:
            h.remove()
        model.train(was_training)
    with torch.no_grad():
        for m in bns:
            total, squares, n = moments[m]
            if n == 0:
                raise UivnavError("no batches to calibrate BatchNorm with")
            mean = total / n
            var = (squares / n - mean * mean).clamp_min(0.0)
            old_scale = m.weight.double() / (m.running_var.double() + m.eps).sqrt()
            # (z − mean)·w'/√(var+eps) + b' = (z − μ₀)·w/√(v₀+eps) + b for every z
            m.bias.copy_(m.bias.double() + (mean - m.running_mean.double()) * old_scale)
            m.weight.copy_(old_scale * (var + m.eps).sqrt())
            m.running_mean.copy_(mean)
            m.running_var.copy_(var)
