"""ONNX export of the perception nets and ONNX Runtime sessions.

Exports take ``rgb`` float32 (N, 3, H, W) in [0, 1] (N dynamic, H and W the net's input size) and
give ``depth`` (metres) or ``seg_logits`` (N, 1, H, W). The checkpoint's metadata travels along
as JSON in the model's ``metadata_props`` under the key ``uivnav``.
"""

from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

from uivnav.errors import UivnavError

if TYPE_CHECKING:
    from uivnav.perception.nets import Checkpoint, UNet

OPSET = 17
META_KEY = "uivnav"
INPUT_NAME = "rgb"
OUTPUT_NAMES = {"depth": "depth", "seg": "seg_logits"}


def export_bytes(model: UNet, info: Checkpoint, opset: int = OPSET) -> bytes:
    """The ONNX model of ``model`` (eval mode, float32) with ``info``'s metadata embedded."""
    import onnx
    import torch

    if opset < 17:
        raise UivnavError(f"opset must be ≥ 17, got {opset}")
    model = model.eval().float()
    h, w = info.config.input_size
    out_name = OUTPUT_NAMES[info.config.kind]
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        torch.onnx.export(
            model,
            (torch.zeros(1, 3, h, w),),
            buf,
            input_names=[INPUT_NAME],
            output_names=[out_name],
            opset_version=opset,
            dynamic_axes={INPUT_NAME: {0: "n"}, out_name: {0: "n"}},
            dynamo=False,
        )
    proto = onnx.load_from_string(buf.getvalue())
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(info.metadata())
    proto.producer_name = "uivnav"
    return proto.SerializeToString()


def export_onnx(model: UNet, info: Checkpoint, path: str | Path, opset: int = OPSET) -> Path:
    """Write ``model`` as ONNX to ``path`` atomically."""
    data = export_bytes(model, info, opset)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    return path


def export_checkpoint(checkpoint: str | Path, path: str | Path | None = None) -> Path:
    """Export a ``.pt`` checkpoint to ONNX (default: the same name with ``.onnx``)."""
    from uivnav.perception.nets import load_checkpoint

    model, info = load_checkpoint(checkpoint)
    return export_onnx(model, info, Path(path) if path else Path(checkpoint).with_suffix(".onnx"))


def read_metadata(model) -> dict | None:
    """The ``uivnav`` metadata of an ONNX file, bytes or session (None for foreign models)."""
    import onnxruntime as ort

    if isinstance(model, ort.InferenceSession):
        props = model.get_modelmeta().custom_metadata_map
    else:
        import onnx

        try:
            proto = (
                onnx.load_from_string(model) if isinstance(model, bytes) else onnx.load(str(model))
            )
        except Exception as exc:  # onnx raises DecodeError, OSError …
            raise UivnavError(
                f"{model} is not a readable ONNX model ({type(exc).__name__})"
            ) from None
        props = {p.key: p.value for p in proto.metadata_props}
    if META_KEY not in props:
        return None
    try:
        return json.loads(props[META_KEY])
    except json.JSONDecodeError:
        raise UivnavError(f"ONNX metadata {META_KEY!r} is not valid JSON") from None


def session(model: str | Path | bytes, threads: int = 2):
    """An ONNX Runtime CPU session: ``threads`` intra-op threads, all graph optimisations."""
    import onnxruntime as ort

    if threads < 1:
        raise UivnavError(f"threads must be ≥ 1, got {threads}")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3
    # no busy-waiting between frames: spinning threads starve everything else on a small CPU
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if not isinstance(model, bytes):
        path = Path(model)
        if not path.is_file():
            raise UivnavError(f"ONNX model {path} does not exist")
        model = str(path)
    try:
        return ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        first = str(exc).splitlines()[0][:200]
        name = "in-memory model" if isinstance(model, bytes) else model
        raise UivnavError(f"ONNX Runtime cannot load {name}: {first}") from None
