"""ONNX export of the policy and an ONNX Runtime session that carries the checkpoint metadata.

The exported graph takes ``ir``: ``uint8 (N, H, W, 3)`` (normalisation inside) — and, for a
policy with ``PolicyConfig.attitude``, ``pitch``: ``float32 (N, 1)``, the vehicle's pitch in
radians — and returns ``yaw_logits`` and ``pitch_logits`` ``(N, 7)``. The model's
``metadata_props`` hold the checkpoint metadata as JSON under the key ``uivnav``, so a session
rebuilds IR settings and the class-to-angle table from the ``.onnx`` file alone.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError
from uivnav.policy.meta import PolicyMeta

META_KEY = "uivnav"
INPUT, PITCH_INPUT, OUTPUTS = "ir", "pitch", ("yaw_logits", "pitch_logits")


def export_onnx(model, meta: PolicyMeta, path: str | Path) -> Path:
    """Write a :class:`~uivnav.policy.model.PolicyNet` as ONNX (dynamic batch, opset 17) with
    ``meta`` attached, atomically."""
    import onnx
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cfg = model.config
    was_training = model.training
    model = model.eval().cpu()
    dummy = (torch.zeros(1, cfg.height, cfg.width, 3, dtype=torch.uint8),)
    inputs = [INPUT]
    if cfg.attitude:
        dummy, inputs = (*dummy, torch.zeros(1, 1)), [INPUT, PITCH_INPUT]
    tmp = path.with_name(path.name + ".tmp")
    with warnings.catch_warnings():
        # the TorchScript exporter: a single self-contained file, exported in ~1 s
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            dummy,
            str(tmp),
            dynamo=False,
            opset_version=17,
            input_names=inputs,
            output_names=list(OUTPUTS),
            dynamic_axes={name: {0: "batch"} for name in (*inputs, *OUTPUTS)},
        )
    model.train(was_training)
    proto = onnx.load(str(tmp))
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta.to_dict())
    onnx.save(proto, str(tmp))
    os.replace(tmp, path)
    return path


def policy_from_onnx(path: str | Path):
    """``(PolicyNet, PolicyMeta)`` computing what an exported policy computes (its folded
    BatchNorms unfolded, eval mode): the starting point for fine-tuning a shipped policy."""
    from uivnav.perception.finetune import read_onnx, unfolded_state
    from uivnav.policy.model import PolicyNet

    path = Path(path)
    proto, raw = read_onnx(path, META_KEY)
    meta = PolicyMeta.from_dict(raw, source=repr(str(path)))
    model = PolicyNet(meta.config)
    model.load_state_dict(unfolded_state(proto, model, path))
    return model.eval(), meta


class PolicySession:
    """ONNX Runtime inference on IR frames; ``meta`` is the checkpoint's metadata."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise UivnavError(f"policy model {str(path)!r} does not exist")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        # no busy-waiting between runs: the pipeline runs the perception sessions right after
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise UivnavError(f"{str(path)!r} is not a loadable ONNX model ({exc})") from exc
        props = self.session.get_modelmeta().custom_metadata_map
        if META_KEY not in props:
            raise UivnavError(f"{str(path)!r} is an ONNX model without UIVNav policy metadata")
        self.meta = PolicyMeta.from_dict(json.loads(props[META_KEY]), source=repr(str(path)))
        self.path = path
        self.takes_attitude = PITCH_INPUT in {i.name for i in self.session.get_inputs()}

    @property
    def input_size(self) -> tuple[int, int]:
        """(height, width) of the IR the model takes."""
        return self.meta.config.height, self.meta.config.width

    def logits(self, ir: np.ndarray, pitch=None) -> tuple[np.ndarray, np.ndarray]:
        """``uint8 (H, W, 3)`` or ``(N, H, W, 3)`` IR → yaw and pitch logits ``(N, 7)``.
        ``pitch``: the vehicle's pitch (rad; one value or one per frame) for a policy that
        takes its attitude (level when None); other policies ignore it."""
        ir = np.asarray(ir)
        if ir.ndim == 3:
            ir = ir[None]
        h, w = self.input_size
        if ir.dtype != np.uint8 or ir.ndim != 4 or ir.shape[1:] != (h, w, 3):
            raise UivnavError(
                f"policy input must be uint8 (N, {h}, {w}, 3), got {ir.dtype} {ir.shape}"
            )
        feed = {INPUT: np.ascontiguousarray(ir)}
        if self.takes_attitude:
            value = 0.0 if pitch is None else pitch
            column = np.broadcast_to(np.asarray(value, np.float32).reshape(-1, 1), (len(ir), 1))
            if not np.isfinite(column).all():
                raise UivnavError(f"policy pitch input must be finite radians, got {value!r}")
            feed[PITCH_INPUT] = np.ascontiguousarray(column)
        yaw_logits, pitch_logits = self.session.run(list(OUTPUTS), feed)
        return yaw_logits, pitch_logits

    def probs(self, ir: np.ndarray, pitch=None) -> tuple[np.ndarray, np.ndarray]:
        """Softmax class probabilities per axis, ``(N, 7)`` each (``pitch`` as in logits)."""
        return tuple(softmax(z) for z in self.logits(ir, pitch))


def softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)
