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

Each head's probabilities become a class by the policy's own decision rule
(:class:`~uivnav.policy.meta.DecisionRule`, kept in its metadata: argmax for yaw, the rounded
expected class for pitch); ``decision=`` overrides it. ``smoothing = α`` filters the class
probabilities over time, ``p_t = α·p_{t−1} + (1 − α)·p``.

A :class:`~uivnav.perception.memory.SurveyMemory` (``memory=``) makes the IR the *seen*
variant: OOI the memory holds as imaged is drawn as background, so the policy goes to new OOI.
The memory dead-reckons from the actions the Navigator returns and the ``attitude`` passed to
:meth:`Navigator.act` (the autopilot's heading and pitch), never from a position.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np

from uivnav.actions import HOLD, Action
from uivnav.errors import UivnavError
from uivnav.perception.ir import segdepth
from uivnav.perception.memory import SurveyMemory
from uivnav.policy.meta import DecisionRule, choose_classes
from uivnav.policy.onnx_policy import PolicySession
from uivnav.policy.shield import Shield
from uivnav.sensors import Attitude

log = logging.getLogger(__name__)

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
        decision: DecisionRule | None = None,
        smoothing: float = 0.0,
        memory: SurveyMemory | None = None,
        shield: Shield | None = None,
    ) -> None:
        if decision is not None and not isinstance(decision, DecisionRule):
            raise UivnavError(f"navigator decision must be a DecisionRule, got {decision!r}")
        if not 0.0 <= smoothing < 1.0:
            raise UivnavError(f"navigator smoothing must be in [0, 1), got {smoothing!r}")
        self.perception = perception
        self.policy = policy if isinstance(policy, PolicySession) else PolicySession(policy)
        self.decision = decision or self.policy.meta.decision
        self.smoothing = float(smoothing)
        self.memory = memory
        self.shield = shield
        self.ir_spec = self.policy.meta.ir
        self.actions = self.policy.meta.actions
        self.bad_frames = 0
        self.last_warning: str | None = None
        self._last_logged: str | None = None
        self._warned_level = False
        self.reset()

    @classmethod
    def default(
        cls,
        ooi: str = "oyster",
        decision: DecisionRule | None = None,
        smoothing: float = 0.0,
        threads: int = 1,
        models_dir: str | Path = MODELS_DIR,
        memory: SurveyMemory | None = None,
        shield: Shield | None = None,
    ) -> Navigator:
        """The shipped models, listed in ``<models_dir>/manifest.json``::

            {"policy": "policy.onnx",
             "perception": {"oyster": {"depth": "depth.onnx", "seg": "seg_oyster.onnx",
                                       "obstacle_depth": "obstacle_depth.onnx"},
                            "rock": {"depth": "depth.onnx", "seg": "seg_rock.onnx",
                                     "obstacle_depth": "obstacle_depth.onnx"}}}

        Paths are relative to ``models_dir``; ``obstacle_depth`` (optional) is the depth net the
        safety layer reads (without it, the shield reads the IR's depth net). ``threads``: ONNX
        Runtime threads per model; the pipeline runs its models one after another, and one
        thread each is as fast on 2 cores and leaves the other core to the camera and vehicle
        loop. ``memory``: the survey memory (what ``uivnav deploy`` and the benchmark's
        ``uivnav`` fly with).
        """
        policy, perception = shipped_models(ooi, threads, models_dir)
        return cls(perception, policy, decision, smoothing, memory, shield)

    def reset(self) -> None:
        """Forget the temporal smoothing state, the last frame and the memory (start of a run,
        or after a failsafe)."""
        self._state: tuple[np.ndarray, np.ndarray] | None = None
        self.last_ir: np.ndarray | None = None
        self.last_probs: tuple[np.ndarray, np.ndarray] | None = None
        self.last_seen: np.ndarray | None = None
        self.last_depth: np.ndarray | None = None
        if self.memory is not None:
            self.memory.reset()
        if self.shield is not None:
            self.shield.reset()

    # --- the pipeline ------------------------------------------------------------------------
    def act(
        self,
        rgb: np.ndarray,
        truth: tuple[np.ndarray, np.ndarray] | None = None,
        *,
        attitude: Attitude | None = None,
        sonar_m: float | None = None,
    ) -> Action:
        """The action for one camera frame (uint8 H×W×3 RGB); HOLD on a bad frame.

        ``truth`` = the simulator's ``(depth, seg)``, used only by a ground-truth perception;
        ``attitude`` = the autopilot's heading and pitch, for the memory's dead reckoning (and
        the pitch for a policy that takes its attitude: level when unknown);
        ``sonar_m`` = the forward sonar's range for the safety layer (``shield``).
        """
        periods = self.memory.periods if self.memory is not None else 0
        self.last_depth = None
        try:
            ir = self.ir_for(rgb, truth, attitude)
            self._read_obstacles(rgb)
            action = self._act_ir(ir, attitude)
        except BadFrame as exc:
            action = self._hold(str(exc))
        except Exception as exc:  # never stop a vehicle's loop
            action = self._hold(f"unexpected {type(exc).__name__}: {exc}")
        return self._commanded(action, periods, attitude, sonar_m)

    def _commanded(
        self, action: Action, periods: int, attitude: Attitude | None, sonar_m=None
    ) -> Action:
        """The memory's frontier search (when nothing new is in view) and the safety layer's say
        (:mod:`uivnav.policy.shield`) on the policy's action, then tell the memory what is flown
        next (dead-reckoning a frame it did not see)."""
        acted = self.last_probs is not None  # the policy acted on this frame (not a HOLD)
        if self.memory is not None and acted and self.memory.periods != periods:
            action = self.memory.search(action)
        if self.shield is not None:
            pitch = None if attitude is None else attitude.pitch
            heading = None if attitude is None else attitude.heading
            action = self.shield.filter(
                action, depth=self.last_depth, sonar_m=sonar_m, pitch=pitch, heading=heading
            )
        if self.memory is not None:
            if self.memory.periods == periods:
                self.memory.advance(attitude)
            self.memory.command(action)
        return action

    def _read_obstacles(self, rgb: np.ndarray) -> None:
        """Give the shield the obstacle depth net's depth, where the perception has one (the
        IR's depth stays the policy's); raises :class:`BadFrame`."""
        read = getattr(self.perception, "predict_obstacle_depth", None)
        if self.shield is None or read is None:
            return
        try:
            depth = read(rgb)
        except Exception as exc:
            raise BadFrame(f"obstacle depth net failed: {exc}") from exc
        if depth is not None:
            try:
                self.last_depth = _checked_depth(depth)
            except BadFrame as exc:
                raise BadFrame(f"obstacle depth net: {exc}") from None

    def ir_for(self, rgb: np.ndarray, truth=None, attitude: Attitude | None = None) -> np.ndarray:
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
        return self._ir(depth, seg, attitude)

    def act_depth_seg(
        self,
        depth: np.ndarray,
        seg: np.ndarray,
        *,
        attitude: Attitude | None = None,
        sonar_m: float | None = None,
    ) -> Action:
        """The action for a depth map (m) and class ids (e.g. ground truth); HOLD if bad."""
        periods = self.memory.periods if self.memory is not None else 0
        self.last_depth = None
        try:
            action = self._act_ir(self._ir(depth, seg, attitude), attitude)
        except BadFrame as exc:
            action = self._hold(str(exc))
        except Exception as exc:
            action = self._hold(f"unexpected {type(exc).__name__}: {exc}")
        return self._commanded(action, periods, attitude, sonar_m)

    def act_ir(self, ir: np.ndarray, attitude: Attitude | None = None) -> Action:
        """The action for a ready IR image (uint8, the policy's input size); HOLD if bad."""
        try:
            h, w = self.policy.input_size
            if not isinstance(ir, np.ndarray) or ir.dtype != np.uint8 or ir.shape != (h, w, 3):
                raise BadFrame(f"IR must be uint8 ({h}, {w}, 3), got {_describe(ir)}")
            return self._act_ir(ir, attitude)
        except BadFrame as exc:
            return self._hold(str(exc))
        except Exception as exc:
            return self._hold(f"unexpected {type(exc).__name__}: {exc}")

    def _ir(self, depth, seg, attitude: Attitude | None = None) -> np.ndarray:
        depth, seg = _checked_depth(depth), np.asarray(seg)
        if seg.shape != depth.shape or seg.dtype.kind not in "ui":
            raise BadFrame(
                f"seg must be integer class ids of the depth's shape {depth.shape}, "
                f"got {_describe(seg)}"
            )
        if seg.min() < 0 or seg.max() > 2:
            raise BadFrame(f"seg has class ids outside 0..2 (max {int(seg.max())})")
        self.last_depth = depth  # at the camera's resolution, for the shield
        h, w = self.policy.input_size
        if depth.shape != (h, w):
            if abs(depth.shape[1] / depth.shape[0] - w / h) > 0.01 * w / h:
                raise BadFrame(
                    f"depth/seg are {depth.shape[1]}×{depth.shape[0]}, a different aspect ratio "
                    f"from the policy's {w}×{h} input"
                )
            depth = cv2.resize(depth.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
            seg = cv2.resize(seg.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        seen = None
        if self.memory is not None:
            seen = self.last_seen = self.memory.observe(depth, seg, attitude)
        return segdepth(depth, seg, self.ir_spec.max_depth_m, self.ir_spec.cmap, seen)

    def _act_ir(self, ir: np.ndarray, attitude: Attitude | None = None) -> Action:
        level = attitude is None or not np.isfinite(attitude.pitch)
        if level and self.policy.takes_attitude and not self._warned_level:
            log.warning("the policy takes the vehicle's pitch and none is known: taken as level")
            self._warned_level = True
        yaw, pitch = (p[0] for p in self.policy.probs(ir, None if level else attitude.pitch))
        if not (np.isfinite(yaw).all() and np.isfinite(pitch).all()):
            raise BadFrame("the policy returned non-finite probabilities")
        if self._state is not None and self.smoothing > 0:
            a = self.smoothing
            yaw = a * self._state[0] + (1 - a) * yaw
            pitch = a * self._state[1] + (1 - a) * pitch
        self._state = (yaw, pitch)
        self.last_ir, self.last_probs = ir, (yaw, pitch)
        rule = self.decision
        return Action(int(choose_classes(yaw, rule.yaw)), int(choose_classes(pitch, rule.pitch)))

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
        obstacle = entry.get("obstacle_depth")
    except (KeyError, TypeError) as exc:
        known = sorted(manifest.get("perception") or {})
        raise UivnavError(
            f"{str(root / MANIFEST)!r} has no entry {exc} for ooi {ooi!r} (it lists {known})"
        ) from exc
    if obstacle is not None and not isinstance(obstacle, str):
        raise UivnavError(f"{str(root / MANIFEST)!r}: obstacle_depth must be a file name")
    perception = Perception.load(
        root / depth, root / seg, threads=threads,
        obstacle_depth=None if obstacle is None else root / obstacle,
    )  # fmt: skip
    return PolicySession(root / manifest["policy"], threads=threads), perception


def _checked_depth(depth) -> np.ndarray:
    """``depth`` as an array, or :class:`BadFrame` when it is not a usable H×W map in metres."""
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.dtype.kind != "f":
        raise BadFrame(f"depth must be a float H×W map, got {_describe(depth)}")
    finite = np.isfinite(depth)
    if not finite.all():
        raise BadFrame(f"depth has {int((~finite).sum())} NaN/inf pixels")
    if depth.min() < 0:
        raise BadFrame(f"depth has negative values (min {float(depth.min()):.3g} m)")
    if depth.max() <= 0:
        raise BadFrame("depth is all zero (all black): no usable depth")
    return depth


def _describe(x) -> str:
    if isinstance(x, np.ndarray):
        return f"{x.dtype} array of shape {x.shape}"
    return type(x).__name__
