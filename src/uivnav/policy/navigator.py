"""The Navigator: camera frame → perception → IR (Algorithm 1) → policy → action.

The one implementation of the UIVNav pipeline, called by the simulator benchmark, DAgger, the
MAVLink loop and the ROS 2 node. It never raises out of ``act``/``act_ir``: a frame it cannot
use (wrong dtype or shape, a perception failure, depth that is NaN/negative/all zero, seg ids
outside 0..2, an aspect ratio other than the policy's) yields :data:`HOLD` (hold course) and a
logged warning (repeats of one reason are logged every 100th time); ``last_warning`` and
``bad_frames`` say what happened, and ``last_ir``/``last_probs`` are None until the next good
frame.

The IR is always built with the *policy's* colormap and depth scale (recorded in its
checkpoint), at the policy's input size: depth/seg of another size (same aspect ratio) are
resized first (depth by area averaging, seg by nearest neighbour).

``mode="argmax"`` takes the most probable class per axis; ``mode="expectation"`` rounds the
expected class ``Σ k·p_k`` (a softer choice between neighbouring angles). ``smoothing = α``
filters the class probabilities over time, ``p_t = α·p_{t−1} + (1 − α)·p``.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from uivnav.actions import HOLD, N_CLASSES, Action
from uivnav.errors import UivnavError
from uivnav.perception.ir import segdepth
from uivnav.policy.onnx_policy import PolicySession

log = logging.getLogger(__name__)

MODES = ("argmax", "expectation")
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
MANIFEST = "manifest.json"


class BadFrame(Exception):
    """A frame the pipeline cannot act on (turned into HOLD by the Navigator)."""


class Navigator:
    """Perception + IR + policy behind ``act(rgb) -> Action`` (see the module docstring)."""

    def __init__(
        self,
        perception,
        policy: PolicySession | str | Path,
        mode: str = "argmax",
        smoothing: float = 0.0,
    ) -> None:
        if mode not in MODES:
            raise UivnavError(f"navigator mode must be one of {MODES}, got {mode!r}")
        if not 0.0 <= smoothing < 1.0:
            raise UivnavError(f"navigator smoothing must be in [0, 1), got {smoothing!r}")
        self.perception = perception
        self.policy = policy if isinstance(policy, PolicySession) else PolicySession(policy)
        self.mode, self.smoothing = mode, float(smoothing)
        self.ir_spec = self.policy.meta.ir
        self.actions = self.policy.meta.actions
        self.bad_frames = 0
        self.last_warning: str | None = None
        self._last_logged: str | None = None
        self.reset()

    @classmethod
    def default(
        cls,
        ooi: str = "oyster",
        mode: str = "argmax",
        smoothing: float = 0.0,
        threads: int = 1,
        models_dir: str | Path = MODELS_DIR,
    ) -> Navigator:
        """The shipped models, listed in ``<models_dir>/manifest.json``::

            {"policy": "policy.onnx",
             "perception": {"oyster": {"depth": "depth.onnx", "seg": "seg_oyster.onnx"},
                            "rock": {"depth": "depth.onnx", "seg": "seg_rock.onnx"}}}

        Paths are relative to ``models_dir``. ``threads``: ONNX Runtime threads per model; the
        pipeline runs its three models one after another, and one thread each is as fast on 2
        cores and leaves the other core to the camera and vehicle loop.
        """
        policy, perception = shipped_models(ooi, threads, models_dir)
        return cls(perception, policy, mode, smoothing)

    def reset(self) -> None:
        """Forget the temporal smoothing state and the last frame (start of a run)."""
        self._state: tuple[np.ndarray, np.ndarray] | None = None
        self.last_ir: np.ndarray | None = None
        self.last_probs: tuple[np.ndarray, np.ndarray] | None = None

    # --- the pipeline ------------------------------------------------------------------------
    def act(self, rgb: np.ndarray, truth: tuple[np.ndarray, np.ndarray] | None = None) -> Action:
        """The action for one camera frame (uint8 H×W×3 RGB); HOLD on a bad frame.

        ``truth`` = the simulator's ``(depth, seg)``, used only by a ground-truth perception.
        """
        try:
            return self._act_ir(self.ir_for(rgb, truth))
        except BadFrame as exc:
            return self._hold(str(exc))
        except Exception as exc:  # never stop a vehicle's loop
            return self._hold(f"unexpected {type(exc).__name__}: {exc}")

    def ir_for(self, rgb: np.ndarray, truth=None) -> np.ndarray:
        """The IR :meth:`act` feeds the policy for this frame; raises :class:`BadFrame`."""
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8:
            raise BadFrame(f"frame must be a uint8 array, got {_describe(rgb)}")
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise BadFrame(f"frame must be H×W×3 RGB, got shape {rgb.shape}")
        try:
            if getattr(self.perception, "needs_truth", False):
                depth, seg = self.perception.predict(rgb, truth)
            else:
                depth, seg = self.perception.predict(rgb)
        except Exception as exc:
            raise BadFrame(f"perception failed: {exc}") from exc
        return self._ir(depth, seg)

    def act_depth_seg(self, depth: np.ndarray, seg: np.ndarray) -> Action:
        """The action for a depth map (m) and class ids (e.g. ground truth); HOLD if bad."""
        try:
            return self._act_ir(self._ir(depth, seg))
        except BadFrame as exc:
            return self._hold(str(exc))
        except Exception as exc:
            return self._hold(f"unexpected {type(exc).__name__}: {exc}")

    def act_ir(self, ir: np.ndarray) -> Action:
        """The action for a ready IR image (uint8, the policy's input size); HOLD if bad."""
        try:
            h, w = self.policy.input_size
            if not isinstance(ir, np.ndarray) or ir.dtype != np.uint8 or ir.shape != (h, w, 3):
                raise BadFrame(f"IR must be uint8 ({h}, {w}, 3), got {_describe(ir)}")
            return self._act_ir(ir)
        except BadFrame as exc:
            return self._hold(str(exc))
        except Exception as exc:
            return self._hold(f"unexpected {type(exc).__name__}: {exc}")

    def _ir(self, depth, seg) -> np.ndarray:
        depth, seg = np.asarray(depth), np.asarray(seg)
        if depth.ndim != 2 or depth.dtype.kind != "f":
            raise BadFrame(f"depth must be a float H×W map, got {_describe(depth)}")
        if seg.shape != depth.shape or seg.dtype.kind not in "ui":
            raise BadFrame(
                f"seg must be integer class ids of the depth's shape {depth.shape}, "
                f"got {_describe(seg)}"
            )
        finite = np.isfinite(depth)
        if not finite.all():
            raise BadFrame(f"depth has {int((~finite).sum())} NaN/inf pixels")
        if depth.min() < 0:
            raise BadFrame(f"depth has negative values (min {float(depth.min()):.3g} m)")
        if depth.max() <= 0:
            raise BadFrame("depth is all zero (all black): no usable depth")
        if seg.min() < 0 or seg.max() > 2:
            raise BadFrame(f"seg has class ids outside 0..2 (max {int(seg.max())})")
        h, w = self.policy.input_size
        if depth.shape != (h, w):
            if abs(depth.shape[1] / depth.shape[0] - w / h) > 0.01 * w / h:
                raise BadFrame(
                    f"depth/seg are {depth.shape[1]}×{depth.shape[0]}, a different aspect ratio "
                    f"from the policy's {w}×{h} input"
                )
            depth = cv2.resize(depth.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
            seg = cv2.resize(seg.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        return segdepth(depth, seg, self.ir_spec.max_depth_m, self.ir_spec.cmap)

    def _act_ir(self, ir: np.ndarray) -> Action:
        yaw, pitch = (p[0] for p in self.policy.probs(ir))
        if not (np.isfinite(yaw).all() and np.isfinite(pitch).all()):
            raise BadFrame("the policy returned non-finite probabilities")
        if self._state is not None and self.smoothing > 0:
            a = self.smoothing
            yaw = a * self._state[0] + (1 - a) * yaw
            pitch = a * self._state[1] + (1 - a) * pitch
        self._state = (yaw, pitch)
        self.last_ir, self.last_probs = ir, (yaw, pitch)
        return Action(self._choose(yaw), self._choose(pitch))

    def _choose(self, p: np.ndarray) -> int:
        if self.mode == "argmax":
            return int(np.argmax(p))
        return int(np.clip(np.rint(float(np.dot(np.arange(N_CLASSES), p))), 0, N_CLASSES - 1))

    def _hold(self, reason: str) -> Action:
        self.bad_frames += 1
        self.last_warning = reason
        self.last_ir = self.last_probs = None
        if reason != self._last_logged or self.bad_frames % 100 == 1:
            log.warning("navigator holds course (bad frame %d): %s", self.bad_frames, reason)
            self._last_logged = reason
        return HOLD


def read_manifest(models_dir: str | Path = MODELS_DIR) -> tuple[Path, dict]:
    """The models folder and its parsed ``manifest.json`` (see :meth:`Navigator.default`)."""
    root = Path(models_dir)
    path = root / MANIFEST
    if not path.is_file():
        raise UivnavError(
            f"no shipped models: {str(path)!r} is missing (train them, e.g. with "
            "`uivnav reproduce`, or build a Navigator from your own model files)"
        )
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UivnavError(f"{str(path)!r} is not valid JSON ({exc})") from exc
    if not isinstance(manifest, dict) or not isinstance(manifest.get("policy"), str):
        raise UivnavError(f"{str(path)!r} names no policy model (key 'policy')")
    return root, manifest


def shipped_models(
    ooi: str = "oyster", threads: int = 1, models_dir: str | Path = MODELS_DIR
) -> tuple[PolicySession, object]:
    """The policy session and the perception of ``ooi`` listed in ``manifest.json``."""
    from uivnav.perception.infer import Perception

    root, manifest = read_manifest(models_dir)
    try:
        entry = manifest["perception"][ooi]
        depth, seg = entry["depth"], entry["seg"]
    except (KeyError, TypeError) as exc:
        known = sorted(manifest.get("perception") or {})
        raise UivnavError(
            f"{str(root / MANIFEST)!r} has no entry {exc} for ooi {ooi!r} (it lists {known})"
        ) from exc
    perception = Perception.load(root / depth, root / seg, threads=threads)
    return PolicySession(root / manifest["policy"], threads=threads), perception


def _describe(x) -> str:
    if isinstance(x, np.ndarray):
        return f"{x.dtype} array of shape {x.shape}"
    return type(x).__name__


class NavigatorController:
    """The Navigator as a simulator :class:`~uivnav.sim.controller.Controller`.

    ``uivnav``: the trained nets see ``obs.rgb``. ``uivnav-gt-ir`` (an ablation): a
    ground-truth perception passes ``obs.depth``/``obs.seg`` through, skipping the nets.
    """

    needs_frames = True

    def __init__(self, navigator: Navigator, name: str | None = None) -> None:
        self.navigator = navigator
        gt = getattr(navigator.perception, "needs_truth", False)
        self.name = name or ("uivnav-gt-ir" if gt else "uivnav")

    @classmethod
    def ground_truth_ir(
        cls, policy: PolicySession | str | Path, mode: str = "argmax", smoothing: float = 0.0
    ) -> NavigatorController:
        """The ``uivnav-gt-ir`` controller: ground-truth IR into the policy."""
        from uivnav.perception.infer import Perception

        session = policy if isinstance(policy, PolicySession) else PolicySession(policy)
        ir = session.meta.ir
        perception = Perception.ground_truth(ir.max_depth_m, ir.cmap)
        return cls(Navigator(perception, session, mode, smoothing), "uivnav-gt-ir")

    def reset(self, prior, start, vehicle, rng) -> None:
        if vehicle.actions != self.navigator.actions:
            log.warning(
                "the vehicle's action table %s differs from the policy's %s",
                vehicle.actions.to_dict(),
                self.navigator.actions.to_dict(),
            )
        self.navigator.reset()

    def act(self, obs) -> Action:
        return self.navigator.act(obs.rgb, (obs.depth, obs.seg))

    def done(self) -> bool:
        return False


# --- benchmark methods (uivnav.evaluate.benchmark registers these by name) ----------------------


def check_shipped_models(models_dir: str | None = None) -> str | None:
    """None when the shipped policy can be flown, else why not."""
    try:
        root, manifest = read_manifest(models_dir or MODELS_DIR)
    except UivnavError as exc:
        return str(exc)
    policy = root / manifest["policy"]
    return None if policy.is_file() else f"policy model {str(policy)!r} is missing"


def uivnav_controller(ctx) -> NavigatorController:
    """``uivnav``: the shipped nets and policy for the site's OOI, on rendered RGB."""
    nav = Navigator.default(ctx.site.ooi, models_dir=ctx.models_dir or MODELS_DIR)
    return NavigatorController(nav, "uivnav")


def gt_ir_controller(ctx) -> NavigatorController:
    """``uivnav-gt-ir``: the shipped policy on ground-truth IR (an ablation)."""
    root, manifest = read_manifest(ctx.models_dir or MODELS_DIR)
    return NavigatorController.ground_truth_ir(root / manifest["policy"])


# --- speed benchmark ---------------------------------------------------------------------------


@dataclass(frozen=True)
class PipelineBench:
    """``uivnav bench pipeline``: time RGB → depth + seg → IR → policy → action per frame.

    ``backbones``: ``"default"`` means the shipped policy when ``models/manifest.json`` exists,
    else a random-init :data:`~uivnav.policy.model.DEFAULT_BACKBONE` (speed does not depend
    on the weights); other names are random-init policies of that backbone. Perception is the
    shipped nets, else random-init ``perception_preset`` nets. Each stage reports the median
    and p90 wall-clock latency, the rate, and ``*_cpu_ms``, the median CPU time of this process
    per frame (all its threads), which other processes on a shared machine do not inflate.
    """

    backbones: tuple[str, ...] = ("default", "resnet50")
    frames: int = 200
    warmup: int = 20
    threads: int = 1
    width: int = 160
    height: int = 120
    perception_preset: str = "quick"
    seed: int = 0
    models_dir: str = str(MODELS_DIR)
    progress: bool = True

    def __post_init__(self) -> None:
        from uivnav.policy.meta import BACKBONES

        bad = [b for b in self.backbones if b not in ("default", *BACKBONES)]
        if bad or not self.backbones:
            raise UivnavError(f"unknown backbone(s) {bad}; choose from {('default', *BACKBONES)}")
        if not 1 <= self.frames <= 100000 or not 0 <= self.warmup <= 10000:
            raise UivnavError(
                f"frames must be ≥ 1 and warmup ≥ 0, got {self.frames}, {self.warmup}"
            )
        if not 1 <= self.threads <= 256:
            raise UivnavError(f"threads must be in 1..256, got {self.threads}")


def _timings(fn, frames: list[np.ndarray], n: int, warmup: int, desc: str, progress: bool):
    """Wall-clock and process-CPU milliseconds per call (CPU time ignores other processes)."""
    for i in range(warmup):
        fn(frames[i % len(frames)])
    wall, cpu = np.empty(n), np.empty(n)
    for i in tqdm(range(n), desc=desc, unit="frame", disable=not progress, leave=False):
        t, c = time.perf_counter(), time.process_time()
        fn(frames[i % len(frames)])
        wall[i], cpu[i] = (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3
    return wall, cpu


def _stats(timed: tuple[np.ndarray, np.ndarray], prefix: str) -> dict:
    wall, cpu = timed
    med = float(np.median(wall))
    return {
        f"{prefix}_ms": round(med, 3),
        f"{prefix}_p90_ms": round(float(np.percentile(wall, 90)), 3),
        f"{prefix}_hz": round(1000.0 / med, 1),
        f"{prefix}_cpu_ms": round(float(np.median(cpu)), 3),
    }


def bench_pipeline(cfg: PipelineBench, json_path: Path | None = None) -> dict:
    """Median / p90 latency and rate of the whole pipeline for each backbone (see the class);
    also written to ``json_path`` (atomically) when given."""
    import platform
    import tempfile

    import torch

    from uivnav.perception.infer import Perception
    from uivnav.policy.model import DEFAULT_BACKBONE, PolicyConfig, PolicyMeta, PolicyNet
    from uivnav.policy.onnx_policy import export_onnx

    shipped = (Path(cfg.models_dir) / MANIFEST).is_file()
    rng = np.random.default_rng(cfg.seed)
    frames = [rng.integers(0, 256, (cfg.height, cfg.width, 3), np.uint8) for _ in range(8)]
    if shipped:
        default_nav = Navigator.default(threads=cfg.threads, models_dir=cfg.models_dir)
        perception = default_nav.perception
    else:
        size = (cfg.height, cfg.width)
        perception = Perception.random_init(cfg.perception_preset, size, cfg.seed, cfg.threads)
    result: dict = {
        "frame": f"{cfg.width}x{cfg.height} RGB uint8 (random pixels)",
        "threads": cfg.threads,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "onnxruntime_threads": cfg.threads,
        "frames": cfg.frames,
        "load_average_1m": round(os.getloadavg()[0], 2),
        "perception": perception.describe(),
        "weights": "shipped models" if shipped else "random-init (no shipped models)",
        "target": {"hz": 30.0, "p90_ms": 33.0},
        "by_backbone": {},
    }
    per = _timings(perception.predict, frames, cfg.frames, cfg.warmup, "perception", cfg.progress)
    result |= _stats(per, "perception")
    torch.manual_seed(cfg.seed)
    with tempfile.TemporaryDirectory() as tmp:
        for name in dict.fromkeys(cfg.backbones):
            if name == "default" and shipped:
                nav, backbone = default_nav, default_nav.policy.meta.config.backbone
            else:
                backbone = DEFAULT_BACKBONE if name == "default" else name
                model = PolicyNet(PolicyConfig(backbone, cfg.height, cfg.width)).eval()
                path = export_onnx(model, PolicyMeta(model.config), Path(tmp) / f"{backbone}.onnx")
                nav = Navigator(perception, PolicySession(path, threads=cfg.threads))
            irs = [nav._ir(*perception.predict(f)) for f in frames]
            pol = _timings(nav.policy.probs, irs, cfg.frames, cfg.warmup, backbone, cfg.progress)
            whole = _timings(nav.act, frames, cfg.frames, cfg.warmup, "pipeline", cfg.progress)
            if nav.bad_frames:
                raise UivnavError(f"benchmark frames were rejected: {nav.last_warning}")
            entry = {"backbone": backbone, **_stats(whole, "pipeline"), **_stats(pol, "policy")}
            entry["meets_target"] = bool(
                entry["pipeline_hz"] >= 30.0 and entry["pipeline_p90_ms"] <= 33.0
            )
            result["by_backbone"][backbone] = entry
            if name == "default":
                result |= {"default_backbone": backbone} | {
                    k: v
                    for k, v in entry.items()
                    if k.startswith("pipeline") or k == "meets_target"
                }
    if json_path is not None:
        json_path = Path(json_path)
        json_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = json_path.with_name(json_path.name + ".tmp")
        tmp.write_text(json.dumps(result, indent=2) + "\n")
        os.replace(tmp, json_path)
    return result
