import json
import logging

import numpy as np
import pytest
import torch

from uivnav.actions import HOLD, Action
from uivnav.errors import UivnavError
from uivnav.perception.infer import Perception
from uivnav.perception.ir import segdepth
from uivnav.policy.controllers import NavigatorController
from uivnav.policy.meta import DecisionRule, choose_classes
from uivnav.policy.model import PolicyConfig, PolicyMeta, PolicyNet
from uivnav.policy.navigator import Navigator
from uivnav.policy.onnx_policy import PolicySession, export_onnx
from uivnav.sensors import Attitude
from uivnav.sim.controller import Observation
from uivnav.sim.vehicle import Pose, VehicleConfig

from .synth import H, W, rule_frame


@pytest.fixture(scope="module")
def policy_path(tmp_path_factory):
    torch.manual_seed(0)
    model = PolicyNet(PolicyConfig(height=H, width=W)).eval()
    return export_onnx(model, PolicyMeta(model.config), tmp_path_factory.mktemp("nav") / "p.onnx")


class FakePerception:
    """Returns whatever depth/seg it is given (or raises)."""

    def __init__(self, depth, seg, error=None):
        self.depth, self.seg, self.error = depth, seg, error

    def predict(self, rgb):
        if self.error:
            raise self.error
        return self.depth, self.seg


def _frame(seed=0, left=True):
    depth, seg, *_ = rule_frame(np.random.default_rng(seed), left=left, near=False)
    return depth, seg


RGB = np.zeros((H, W, 3), np.uint8)


def test_act_runs_the_pipeline_and_records_ir_and_probs(policy_path):
    depth, seg = _frame()
    nav = Navigator(FakePerception(depth, seg), policy_path)
    action = nav.act(RGB)
    assert np.array_equal(nav.last_ir, segdepth(depth, seg))
    yaw, pitch = nav.last_probs
    assert action == Action(int(yaw.argmax()), int(choose_classes(pitch, "expectation")))
    p_yaw, p_pitch = (p[0] for p in PolicySession(policy_path).probs(nav.last_ir))
    assert np.allclose(yaw, p_yaw) and np.allclose(pitch, p_pitch)
    assert nav.act_ir(nav.last_ir) == action and nav.act_depth_seg(depth, seg) == action
    assert nav.bad_frames == 0


def test_expectation_mode_and_temporal_smoothing(policy_path):
    (d1, s1), (d2, s2) = _frame(1, True), _frame(2, False)
    session = PolicySession(policy_path)
    p1 = [p[0] for p in session.probs(segdepth(d1, s1))]
    p2 = [p[0] for p in session.probs(segdepth(d2, s2))]
    rule = DecisionRule(yaw="expectation", pitch="expectation")
    nav = Navigator(FakePerception(d1, s1), session, rule, smoothing=0.7)
    nav.act_depth_seg(d1, s1)
    action = nav.act_depth_seg(d2, s2)
    for got, a, b in zip(nav.last_probs, p1, p2, strict=True):
        assert np.allclose(got, 0.7 * a + 0.3 * b)
    expected = [int(np.clip(np.rint(np.dot(np.arange(7), p)), 0, 6)) for p in nav.last_probs]
    assert [action.yaw_class, action.pitch_class] == expected
    nav.reset()
    nav.act_depth_seg(d2, s2)
    assert np.allclose(nav.last_probs[0], p2[0])  # reset forgets the filter state


def test_the_policy_decision_rule_travels_with_it_and_can_be_overridden(policy_path, tmp_path):
    """A policy exported with argmax pitch flies argmax pitch; the Navigator can override it."""
    model, meta = PolicyNet(PolicyConfig()), PolicyMeta()
    torch.manual_seed(0)
    argmax = tmp_path / "argmax.onnx"
    export_onnx(model.eval(), PolicyMeta(decision=DecisionRule(pitch="argmax")), argmax)
    assert PolicySession(argmax).meta.decision == DecisionRule("argmax", "argmax")
    assert meta.decision == DecisionRule("argmax", "expectation")
    depth, seg = _frame(4)
    nav = Navigator(FakePerception(depth, seg), argmax)
    action = nav.act(RGB)
    assert action.pitch_class == int(nav.last_probs[1].argmax())
    nav = Navigator(FakePerception(depth, seg), argmax, DecisionRule(pitch="expectation"))
    assert nav.act(RGB).pitch_class == int(choose_classes(nav.last_probs[1], "expectation"))


def test_a_policy_that_takes_its_attitude_is_given_the_pitch(tmp_path):
    torch.manual_seed(3)
    model = PolicyNet(PolicyConfig(attitude=True)).eval()
    with torch.no_grad():
        model.attitude[0].weight.mul_(30.0)
    path = export_onnx(model, PolicyMeta(model.config), tmp_path / "att.onnx")
    depth, seg = _frame(5)
    nav = Navigator(FakePerception(depth, seg), path)
    session = PolicySession(path)
    for pitch in (-0.3, 0.0, 0.3):
        nav.act(RGB, attitude=Attitude(0.0, pitch))
        assert np.allclose(nav.last_probs[1], session.probs(nav.last_ir, pitch)[1][0])
    nav.act(RGB)  # no attitude: level
    assert np.allclose(nav.last_probs[1], session.probs(nav.last_ir, 0.0)[1][0])
    assert not np.allclose(session.probs(nav.last_ir, 0.3)[1], session.probs(nav.last_ir)[1])


def test_choose_classes_and_bad_decision_rules():
    broad = np.array([0.4, 0.1, 0.1, 0.05, 0.05, 0.1, 0.2])  # a broad belief, heavy at the ends
    assert choose_classes(broad, "argmax") == 0
    assert choose_classes(broad, "expectation") == 2  # Σ k·p = 2.35
    assert choose_classes(np.eye(7), "expectation").tolist() == list(range(7))
    for bad in ("mode", "", None):
        with pytest.raises(UivnavError, match="pitch decision must be one of"):
            DecisionRule(pitch=bad)
    with pytest.raises(UivnavError, match="decision must be a DecisionRule"):
        Navigator(FakePerception(*_frame()), PolicySession.__new__(PolicySession), "argmax")


def test_depth_and_seg_of_another_size_are_resized(policy_path):
    depth, seg = _frame(3)
    big_d, big_s = (
        np.kron(depth, np.ones((2, 2), np.float32)),
        np.kron(seg, np.ones((2, 2), np.uint8)),
    )
    nav = Navigator(FakePerception(big_d, big_s), policy_path)
    nav.act(np.zeros((2 * H, 2 * W, 3), np.uint8))
    assert np.array_equal(nav.last_ir, segdepth(depth, seg)) and nav.bad_frames == 0


BAD = {
    "float frame": (RGB.astype(np.float32), None, None, "uint8"),
    "grey frame": (RGB[..., 0], None, None, "H×W×3"),
    "no frame": (None, None, None, "uint8"),
    "NaN depth": (RGB, "nan", None, "NaN/inf"),
    "black depth": (RGB, "zero", None, "all zero"),
    "negative depth": (RGB, "neg", None, "negative"),
    "bad seg ids": (RGB, None, "big", "outside 0..2"),
    "float seg": (RGB, None, "float", "integer class ids"),
    "other aspect": (RGB, "wide", None, "aspect ratio"),
    "perception error": (RGB, "raise", None, "perception failed: boom"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_frames_hold_course_and_log_never_raise(policy_path, caplog, case):
    rgb, dmod, smod, message = BAD[case]
    depth, seg = _frame()
    error = None
    if dmod == "nan":
        depth = depth.copy()
        depth[3, 4] = np.nan
    elif dmod == "zero":
        depth = np.zeros_like(depth)
    elif dmod == "neg":
        depth = depth - 100
    elif dmod == "wide":
        depth, seg = np.ones((H, 3 * W), np.float32), np.zeros((H, 3 * W), np.uint8)
    elif dmod == "raise":
        error = RuntimeError("boom")
    if smod == "big":
        seg = seg + 5
    elif smod == "float":
        seg = seg.astype(np.float32)
    nav = Navigator(FakePerception(depth, seg, error), policy_path)
    with caplog.at_level(logging.WARNING, logger="uivnav.policy.navigator"):
        assert nav.act(rgb) == HOLD
    assert message in nav.last_warning and message in caplog.text
    assert nav.bad_frames == 1 and nav.last_ir is None


def test_bad_ir_holds_and_repeated_warnings_are_rate_limited(policy_path, caplog):
    nav = Navigator(FakePerception(*_frame()), policy_path)
    nav.act(RGB)
    assert nav.last_ir is not None
    with caplog.at_level(logging.WARNING, logger="uivnav.policy.navigator"):
        for _ in range(150):
            assert nav.act_ir(np.zeros((H + 1, W, 3), np.uint8)) == HOLD
    assert nav.bad_frames == 150 and len(caplog.records) == 2  # bad frames 1 and 101
    assert "IR must be uint8 (24, 32, 3)" in nav.last_warning
    assert nav.last_ir is None and nav.last_probs is None  # nothing stale from the good frame


def test_controllers_use_rgb_or_ground_truth(policy_path):
    depth, seg = _frame(4)
    obs = Observation(Pose(1, 1, 5), 0, 0.0, RGB, depth, seg)
    nav = Navigator(FakePerception(depth, seg), policy_path)
    ctrl = NavigatorController(nav)
    assert ctrl.name == "uivnav" and ctrl.needs_frames and not ctrl.done()
    ctrl.reset(None, obs.pose, VehicleConfig(), np.random.default_rng(0))
    expected = ctrl.act(obs)
    gt = NavigatorController.ground_truth_ir(policy_path)
    assert gt.name == "uivnav-gt-ir"
    assert gt.act(obs) == expected  # same IR, same policy
    assert np.array_equal(gt.navigator.last_ir, nav.last_ir)


@pytest.fixture(scope="module")
def shipped_dir(policy_path, tmp_path_factory):
    """A models folder like src/uivnav/models: tiny nets, the policy and manifest.json."""
    from uivnav.perception.nets import Checkpoint, build, preset
    from uivnav.perception.onnx_io import export_onnx as export_net

    root = tmp_path_factory.mktemp("models")
    for kind in ("depth", "seg"):
        cfg = preset("tiny", kind, input_size=(H, W))
        export_net(build(cfg, 0), Checkpoint(cfg), root / f"{kind}.onnx")
    (root / "policy.onnx").write_bytes(policy_path.read_bytes())
    manifest = {
        "policy": "policy.onnx",
        "perception": {"oyster": {"depth": "depth.onnx", "seg": "seg.onnx"}},
    }
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


def test_default_loads_the_manifest_models(shipped_dir, tmp_path):
    with pytest.raises(UivnavError, match="manifest.json' is missing"):
        Navigator.default(models_dir=tmp_path)
    nav = Navigator.default("oyster", models_dir=shipped_dir)
    assert isinstance(nav.perception, Perception)
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), np.uint8)
    action = nav.act(rgb)
    assert isinstance(action, Action) and nav.last_ir is not None and nav.bad_frames == 0
    with pytest.raises(UivnavError, match="for ooi 'rock'"):
        Navigator.default("rock", models_dir=shipped_dir)


def test_the_shield_reads_the_obstacle_depth_net_of_the_manifest(shipped_dir, tmp_path):
    from uivnav.perception.nets import Checkpoint, build, preset
    from uivnav.perception.onnx_io import export_onnx as export_net
    from uivnav.policy.shield import Shield

    root = tmp_path / "models"
    root.mkdir()
    for f in shipped_dir.iterdir():
        (root / f.name).write_bytes(f.read_bytes())
    cfg = preset("tiny", "depth", input_size=(H, W))
    export_net(build(cfg, 1), Checkpoint(cfg), root / "obstacle_depth.onnx")
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["perception"]["oyster"]["obstacle_depth"] = "obstacle_depth.onnx"
    (root / "manifest.json").write_text(json.dumps(manifest))
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), np.uint8)
    plain, both = (Navigator.default("oyster", models_dir=d) for d in (shipped_dir, root))
    for nav in (plain, both):
        nav.shield = Shield()
        nav.act(rgb)
    np.testing.assert_array_equal(plain.last_ir, both.last_ir)  # the policy's input is the same
    np.testing.assert_array_equal(both.last_depth, both.perception.predict_obstacle_depth(rgb))
    assert not np.array_equal(both.last_depth, plain.last_depth)
    bad = np.full((H, W), np.nan, np.float32)  # a broken obstacle net: hold, never a blind shield
    both.perception.predict_obstacle_depth = lambda rgb: bad
    held = both.bad_frames
    both.act(rgb)
    assert both.bad_frames == held + 1 and "obstacle depth net" in both.last_warning
    unshielded = Navigator.default("oyster", models_dir=root)  # no shield: the net is not run
    unshielded.perception.predict_obstacle_depth = lambda rgb: bad
    unshielded.act(rgb)
    assert unshielded.bad_frames == 0
    manifest["perception"]["oyster"]["obstacle_depth"] = 3
    (root / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(UivnavError, match="obstacle_depth must be a file name"):
        Navigator.default("oyster", models_dir=root)


def test_benchmark_methods_fly_the_shipped_models(shipped_dir, tmp_path):
    from uivnav.evaluate.benchmark import METHODS, MethodContext
    from uivnav.sim.camera import CameraConfig
    from uivnav.sim.world import SiteMap

    site = SiteMap("s", np.zeros((20, 20), np.uint8), 0.5)
    ctx = MethodContext(site, CameraConfig(), VehicleConfig(), 0, str(shipped_dir))
    depth, seg = _frame(5)
    big = (np.kron(depth, np.ones((2, 2), np.float32)), np.kron(seg, np.ones((2, 2), np.uint8)))
    obs = Observation(Pose(1, 1, 5), 0, 0.0, np.zeros((2 * H, 2 * W, 3), np.uint8), *big)
    for name in ("uivnav", "uivnav-gt-ir"):
        spec = METHODS[name]
        assert spec.unavailable(str(shipped_dir)) is None
        assert "missing" in spec.unavailable(str(tmp_path))
        ctrl = spec.build(ctx)
        assert ctrl.name == name and ctrl.needs_frames
        ctrl.reset(site, obs.pose, VehicleConfig(), np.random.default_rng(0))
        assert isinstance(ctrl.act(obs), Action) and ctrl.navigator.bad_frames == 0
