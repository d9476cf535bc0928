"""Run-time perception: camera frame → (depth, OOI mask) → IR, from one of three sources.

- ``Perception.load(depth, seg)``: our trained nets, as ``.onnx`` exports or ``.pt`` checkpoints
  (exported in memory), run with ONNX Runtime.
- The same call with a user's own ONNX models. **Contract**: one float32 input of rank 4,
  NCHW, 3 channels, RGB in [0, 1] (normalise inside the model); static H and W are honoured by
  resizing the frame, dynamic ones get the frame as it is. The depth model's first output is
  (N, 1, h, w) or (N, h, w): metres (``DepthSpec("metric")``), relative depth times a scale
  (``DepthSpec("relative", scale)``) or inverse depth (``DepthSpec("inverse", scale)``:
  depth = scale / output). The seg model's first output is logits (N, C, h, w) (or (N, h, w) for
  C = 1): with C = 1 the OOI is logit > 0, with C > 1 it is ``argmax == SegSpec.ooi_channel``.
  Outputs are resized back to the frame size.
- ``Perception.ground_truth()``: the simulator's depth and seg passed through (ablation).

A perception may also hold an *obstacle depth net* (``obstacle_depth``, ours): a depth net
trained for obstacles within the stopping distance, which only the safety layer reads
(``predict_obstacle_depth``); the IR and the survey memory keep the depth net the policy was
trained on, so the policy's input does not change with it.

``predict(rgb)`` returns ``(depth float32 HxW metres, seg uint8 HxW)`` with seg 1 on the OOI and
0 elsewhere (the nets do not separate sand from obstacles; the IR needs only the OOI).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from uivnav.errors import UivnavError, require_positive
from uivnav.io.sitemap import OBSTACLE
from uivnav.perception.ir import DEFAULT_CMAP, segdepth
from uivnav.perception.onnx_io import read_metadata, session

ROLES = ("depth", "seg")
DEPTH_MODES = ("metric", "relative", "inverse")
DEFAULT_MAX_DEPTH_M = 20.0


@dataclass(frozen=True)
class DepthSpec:
    """How to read a depth model's output (see the module docstring)."""

    mode: str = "metric"
    scale: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in DEPTH_MODES:
            raise UivnavError(f"depth mode must be one of {DEPTH_MODES}, got {self.mode!r}")
        if self.mode != "metric" and not (self.scale is not None and self.scale > 0):
            raise UivnavError(f"depth mode {self.mode!r} needs a positive scale, got {self.scale}")


@dataclass(frozen=True)
class SegSpec:
    """Which output channel of a multi-class segmentation model is the OOI."""

    ooi_channel: int = 0

    def __post_init__(self) -> None:
        if self.ooi_channel < 0:
            raise UivnavError(f"ooi_channel must be ≥ 0, got {self.ooi_channel}")


class OnnxModel:
    """One ONNX depth or segmentation model, checked against the input contract at load."""

    def __init__(
        self, model: str | Path | bytes, role: str, threads: int = 2, name: str | None = None
    ) -> None:
        self.name = name or ("in-memory model" if isinstance(model, bytes) else str(model))
        self.role = role
        self.session = session(model, threads)
        self.metadata = read_metadata(self.session)
        if self.metadata is not None and self.metadata.get("kind") != role:
            raise UivnavError(
                f"{self.name} is a UIVNav {self.metadata.get('kind')!r} model, "
                f"expected a {role!r} model"
            )
        inputs = self.session.get_inputs()
        if len(inputs) != 1:
            raise UivnavError(f"{self.name}: expected one input, the model has {len(inputs)}")
        inp = inputs[0]
        shape = list(inp.shape)
        if len(shape) != 4 or shape[1] != 3:
            raise UivnavError(
                f"{self.name}: input {inp.name!r} has shape {shape}; expected float32 "
                "(N, 3, H, W) RGB in [0, 1]"
            )
        if inp.type != "tensor(float)":
            raise UivnavError(f"{self.name}: input {inp.name!r} is {inp.type}, expected float32")
        self.input_name = inp.name
        h, w = shape[2], shape[3]
        self.input_hw = (h, w) if isinstance(h, int) and isinstance(w, int) else None

    def run(self, rgb: np.ndarray) -> np.ndarray:
        """Model output for one uint8 HxWx3 frame, as (C, h, w) float32."""
        if self.input_hw is not None and rgb.shape[:2] != self.input_hw:
            h, w = self.input_hw
            shrink = h < rgb.shape[0] or w < rgb.shape[1]
            rgb = cv2.resize(
                rgb, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
            )
        x = rgb.transpose(2, 0, 1)[None].astype(np.float32)
        x *= np.float32(1.0 / 255.0)
        try:
            out = np.asarray(self.session.run(None, {self.input_name: x})[0], dtype=np.float32)
        except Exception as exc:  # onnxruntime's own exception types
            first = str(exc).splitlines()[0][:200]
            raise UivnavError(f"{self.name} failed on a {list(x.shape)} input: {first}") from None
        if out.ndim == 3:
            out = out[:, None]
        if out.ndim != 4 or out.shape[0] != 1:
            raise UivnavError(
                f"{self.name}: output shape {list(out.shape)}; expected (N, C, H, W) or (N, H, W)"
            )
        return out[0]


def _resize(arr: np.ndarray, hw: tuple[int, int], interpolation=cv2.INTER_LINEAR) -> np.ndarray:
    if arr.shape[:2] == hw:
        return arr
    return cv2.resize(arr, (hw[1], hw[0]), interpolation=interpolation)


class Perception:
    """Frame → (depth, seg), from trained/user ONNX models or the simulator's ground truth."""

    def __init__(
        self,
        depth: OnnxModel | None,
        seg: OnnxModel | None,
        depth_spec: DepthSpec | None = None,
        seg_spec: SegSpec | None = None,
        max_depth_m: float | None = None,
        cmap: str | None = None,
        source: str = "onnx",
        obstacle_depth: OnnxModel | None = None,
    ) -> None:
        if (depth is None) != (seg is None):
            raise UivnavError("give both a depth and a segmentation model (or neither, for GT)")
        self.depth_model, self.seg_model = depth, seg
        self.depth_spec = depth_spec or DepthSpec()
        self.seg_spec = seg_spec or SegSpec()
        dmeta = (depth.metadata or {}) if depth else {}
        smeta = (seg.metadata or {}) if seg else {}
        self.max_depth_m = float(max_depth_m or dmeta.get("max_depth_m") or DEFAULT_MAX_DEPTH_M)
        self.cmap = cmap or smeta.get("cmap") or dmeta.get("cmap") or DEFAULT_CMAP
        self.ooi = smeta.get("ooi")
        self.source = source
        self.obstacle_depth_model = obstacle_depth

    # --- constructors ----------------------------------------------------------------------
    @classmethod
    def load(
        cls,
        depth: str | Path,
        seg: str | Path,
        threads: int = 2,
        depth_spec: DepthSpec | None = None,
        seg_spec: SegSpec | None = None,
        max_depth_m: float | None = None,
        cmap: str | None = None,
        obstacle_depth: str | Path | None = None,
    ) -> Perception:
        """Models from ``.onnx`` files (ours or a user's) or our ``.pt`` checkpoints;
        ``obstacle_depth``: our obstacle depth net, for the safety layer (metres)."""
        models = [
            OnnxModel(_onnx_source(p, role), role, threads, str(p))
            for p, role in ((depth, "depth"), (seg, "seg"))
        ]
        ours = all(m.metadata is not None for m in models)
        obstacle = None
        if obstacle_depth is not None:
            onnx = _onnx_source(obstacle_depth, "depth")
            obstacle = OnnxModel(onnx, "depth", threads, str(obstacle_depth))
            if obstacle.metadata is None:
                raise UivnavError(f"{obstacle.name}: the obstacle depth net must be one of ours")
        return cls(
            *models, depth_spec, seg_spec, max_depth_m, cmap,
            source="onnx" if ours else "user-onnx", obstacle_depth=obstacle,
        )  # fmt: skip

    @classmethod
    def random_init(
        cls, preset_name: str = "quick", input_size=(120, 160), seed: int = 0, threads: int = 2
    ) -> Perception:
        """Freshly initialised nets (for timing: speed does not depend on the weights)."""
        from uivnav.perception.nets import Checkpoint, build, preset
        from uivnav.perception.onnx_io import export_bytes

        models = []
        for kind in ("depth", "seg"):
            cfg = preset(preset_name, kind, input_size=tuple(input_size))
            data = export_bytes(build(cfg, seed), Checkpoint(cfg))
            models.append(OnnxModel(data, kind, threads, f"random-init {preset_name} {kind} net"))
        return cls(*models, source="random-init")

    @classmethod
    def ground_truth(cls, max_depth_m: float = DEFAULT_MAX_DEPTH_M, cmap: str = DEFAULT_CMAP):
        """Pass the simulator's depth and seg through (the ``uivnav-gt-ir`` ablation)."""
        return cls(None, None, max_depth_m=max_depth_m, cmap=cmap, source="ground-truth")

    @property
    def needs_truth(self) -> bool:
        return self.depth_model is None

    # --- inference -------------------------------------------------------------------------
    def predict(self, rgb: np.ndarray, truth=None) -> tuple[np.ndarray, np.ndarray]:
        """``(depth float32 HxW metres, seg uint8 HxW)`` for a uint8 HxWx3 RGB frame.

        ``truth`` = ``(depth, seg)`` from the simulator; required (and used) only by the
        ground-truth source.
        """
        rgb = _check_rgb(rgb)
        hw = rgb.shape[:2]
        if self.needs_truth:
            if truth is None:
                raise UivnavError("the ground-truth perception source needs the frame's depth/seg")
            depth, seg = (np.asarray(a) for a in truth)
            if depth.shape != hw or seg.shape != hw:
                raise UivnavError(
                    f"ground truth shapes {depth.shape}, {seg.shape} differ from frame {hw}"
                )
            return depth.astype(np.float32, copy=False), seg.astype(np.uint8, copy=False)
        return self._depth(rgb, hw), self._seg(rgb, hw)

    def predict_ir(self, rgb: np.ndarray, truth=None) -> np.ndarray:
        """The SegDepth IR (Algorithm 1) of a frame, with this source's max depth and colormap."""
        depth, seg = self.predict(rgb, truth)
        return segdepth(depth, seg, self.max_depth_m, self.cmap)

    def predict_obstacle_depth(self, rgb: np.ndarray) -> np.ndarray | None:
        """Depth (float32 HxW metres) from the obstacle depth net, None without one."""
        if self.obstacle_depth_model is None:
            return None
        rgb = _check_rgb(rgb)
        return self._depth(rgb, rgb.shape[:2], self.obstacle_depth_model, DepthSpec())

    def _depth(self, rgb: np.ndarray, hw, model=None, spec=None) -> np.ndarray:
        model, spec = model or self.depth_model, spec or self.depth_spec
        out = model.run(rgb)
        if out.shape[0] != 1:
            raise UivnavError(f"{model.name}: depth output has {out.shape[0]} channels, expected 1")
        d = out[0]
        if spec.mode == "relative":
            d = d * np.float32(spec.scale)
        elif spec.mode == "inverse":
            d = np.float32(spec.scale) / np.maximum(d, np.float32(1e-6))
        return np.ascontiguousarray(_resize(d, hw), dtype=np.float32)

    def _seg(self, rgb: np.ndarray, hw) -> np.ndarray:
        out = self.seg_model.run(rgb)
        if out.shape[0] == 1:
            return (_resize(out[0], hw) > 0).astype(np.uint8)
        ch = self.seg_spec.ooi_channel
        if ch >= out.shape[0]:
            raise UivnavError(
                f"{self.seg_model.name}: OOI channel {ch}, but the output has only "
                f"{out.shape[0]} channels"
            )
        mask = (out.argmax(axis=0) == ch).astype(np.uint8)
        return _resize(mask, hw, cv2.INTER_NEAREST)

    def describe(self) -> dict:
        """What this source is (for reports and benchmark JSON)."""
        d = {"source": self.source, "max_depth_m": self.max_depth_m, "cmap": self.cmap}
        if self.depth_model is not None:
            d["depth_model"] = self.depth_model.name
            d["seg_model"] = self.seg_model.name
        if self.obstacle_depth_model is not None:
            d["obstacle_depth_model"] = self.obstacle_depth_model.name
        return d


def _onnx_source(path: str | Path, role: str) -> str | bytes:
    path = Path(path)
    if path.suffix == ".pt":
        from uivnav.perception.nets import load_checkpoint
        from uivnav.perception.onnx_io import export_bytes

        model, info = load_checkpoint(path, kind=role)
        return export_bytes(model, info)
    return str(path)


def _check_rgb(rgb) -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise UivnavError(f"frame must be uint8 (H, W, 3) RGB, got {rgb.dtype} {rgb.shape}")
    return rgb


# --- measuring: quality on a dataset, a picture per stage ---------------------------------


# inner edges of the obstacle range bands, m: within 2 m is the safety layer's stopping distance
OBSTACLE_BANDS_M = (2.0, 4.0, 7.0)


class ObstacleDepthMetrics:
    """Depth on obstacle pixels (seg 2) within the usable range: AbsRel, δ<1.25 and the share
    predicted farther than 1.25× the truth — the dangerous error (the vehicle thinks it has
    room) — overall and per band of true range (``OBSTACLE_BANDS_M`` to the usable range),
    since the nearest obstacles are the ones the safety layer must see."""

    def __init__(self, usable_range_m: float) -> None:
        self.usable = usable_range_m
        self.n = 0
        self.abs_rel = self.too_far = self.delta1 = 0.0
        self.edges = np.array([0.0, *(e for e in OBSTACLE_BANDS_M if e < usable_range_m)])
        self.band_n = np.zeros(len(self.edges), np.int64)
        self.band_far = np.zeros(len(self.edges), np.int64)

    def add(self, pred: np.ndarray, gt: np.ndarray, obstacle: np.ndarray) -> None:
        """Count the pixels where ``obstacle`` (bool, the shape of ``gt``) is true."""
        valid = obstacle & (gt > 0) & (gt <= self.usable)
        p = np.maximum(pred[valid].astype(np.float64), 1e-3)
        g = gt[valid].astype(np.float64)
        far = p > 1.25 * g
        self.n += int(g.size)
        self.abs_rel += float((np.abs(p - g) / g).sum())
        self.too_far += float(far.sum())
        self.delta1 += float((np.maximum(p / g, g / p) < 1.25).sum())
        band = np.searchsorted(self.edges, g, side="left") - 1  # (edge_k, edge_k+1]
        self.band_n += np.bincount(band, minlength=len(self.edges))
        self.band_far += np.bincount(band[far], minlength=len(self.edges))

    def summary(self) -> dict:
        n = max(self.n, 1)
        tops = [*self.edges[1:], self.usable]
        bands = {
            f"{lo:g}-{hi:g}": {"pixels": int(k), "too_far": float(f / k) if k else None}
            for lo, hi, k, f in zip(self.edges, tops, self.band_n, self.band_far, strict=True)
        }
        return {
            "abs_rel": self.abs_rel / n,
            "too_far": self.too_far / n,
            "delta1": self.delta1 / n,
            "usable_range_m": self.usable,
            "pixels": self.n,
            "by_range_m": bands,
        }


def evaluate_perception(
    perception: Perception, dataset: str | Path, usable_range_m: float = 10.0, progress=True
) -> dict:
    """Depth, obstacle-depth and OOI metrics of ``perception`` (the run-time path) on every
    frame of a dataset. A dataset without ``depth/`` (own footage with hand-drawn masks in
    ``seg/``) gets OOI metrics over all pixels only (``depth`` and ``obstacles`` None)."""
    import torch
    from tqdm import tqdm

    from uivnav.perception.dataset import FrameDataset
    from uivnav.perception.train import DepthMetrics, SegMetrics

    require_positive(usable_range_m, "usable range", "metres")
    ds = FrameDataset(dataset)
    if not ds.has("seg"):
        raise UivnavError(
            f"{ds.root} has no seg/ masks to score (own footage: add masks with "
            "`uivnav dataset --from-images DIR --masks MASKS`)"
        )
    ranged = ds.has("depth")
    if perception.needs_truth and not ranged:
        raise UivnavError(f"{ds.root} has no depth/: the ground-truth source cannot run on it")
    dm, sm = DepthMetrics(usable_range_m), SegMetrics(usable_range_m)
    om = ObstacleDepthMetrics(usable_range_m)
    for i in tqdm(range(len(ds)), desc="evaluating", disable=not progress):
        if ranged:
            rgb, depth, seg = ds.read(i)
            pd_, ps = perception.predict(rgb, (depth, seg))
            gt_d = torch.from_numpy(depth)
            dm.add(torch.from_numpy(pd_), gt_d)
            om.add(pd_, depth, seg == OBSTACLE)
        else:
            rgb, seg = ds.read_rgb(i), ds.read_seg(i)
            pd_, ps = perception.predict(rgb)
            gt_d = None
        sm.add(torch.from_numpy(ps.astype(np.float32) * 2 - 1), torch.from_numpy(seg == 1), gt_d)
    return {
        "dataset": str(dataset),
        "frames": len(ds),
        "sites": len(set(ds.sites())),
        "oois": ds.oois(),
        "perception": perception.describe(),
        "depth": dm.summary() if ranged else None,
        "obstacles": om.summary() if ranged else None,
        "seg": sm.summary(),
    }


def _depth_vis(depth: np.ndarray, max_depth_m: float) -> np.ndarray:
    from matplotlib import colormaps

    d = np.clip(depth / max_depth_m, 0, 1)
    return (colormaps["magma_r"](d)[..., :3] * 255).astype(np.uint8)


def stages_panel(
    perception: Perception,
    dataset: str | Path,
    out: str | Path,
    n_frames: int = 3,
    seed: int = 0,
) -> Path:
    """A PNG with one row per frame: RGB | predicted depth | predicted mask | IR | ground-truth IR.

    Frames are drawn (seeded) from different sites among those whose ground truth shows OOI
    within the usable range.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uivnav.perception.dataset import FrameDataset

    if n_frames < 1:
        raise UivnavError(f"frames must be ≥ 1, got {n_frames}")
    ds = FrameDataset(dataset)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(ds))
    chosen, sites = [], set()
    for i in order:
        if len(chosen) == n_frames:
            break
        rgb, depth, seg = ds.read(int(i))
        share = float(((seg == 1) & (depth <= 10.0)).mean())
        site = ds.frames["world"].iloc[int(i)]
        if 0.05 <= share <= 0.7 and (site not in sites or len(sites) >= len(set(ds.sites()))):
            chosen.append((rgb, depth, seg))
            sites.add(site)
    if not chosen:
        raise UivnavError(f"no frame of {dataset} shows OOI within 10 m")
    titles = ["RGB", "predicted depth", "predicted OOI mask", "IR (predicted)", "IR (ground truth)"]
    fig, axes = plt.subplots(len(chosen), 5, figsize=(12.5, 2.1 * len(chosen) + 0.4), squeeze=False)
    md = perception.max_depth_m
    for r, (rgb, depth, seg) in enumerate(chosen):
        pd_, ps = perception.predict(rgb, (depth, seg))
        row = [
            rgb,
            _depth_vis(pd_, md),
            ps * 255,
            segdepth(pd_, ps, md, perception.cmap),
            segdepth(depth, seg, md, perception.cmap),
        ]
        for c, img in enumerate(row):
            ax = axes[r, c]
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0, vmax=255)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(titles[c], fontsize=10)
    src = perception.describe()
    fig.suptitle(
        f"perception stages — source: {src['source']}; depth 0–{md:g} m (dark = far)", fontsize=10
    )
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, out)
    return out
