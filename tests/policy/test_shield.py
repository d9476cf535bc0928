"""The safety layer: thresholds from the vehicle, slow / stop-and-turn / hold, sonar handling."""

import logging
import math
from functools import partial

import numpy as np
import pytest

from uivnav.actions import STOP, Action
from uivnav.errors import UivnavError
from uivnav.policy.shield import Shield, ShieldConfig
from uivnav.sim.camera import CameraConfig, camera_to_world

from .synth import H, W

CAM = CameraConfig(80, 60)


def _body_rays(cam: CameraConfig, pitch: float = 0.0) -> np.ndarray:
    """The pixel rays (N×3; a pixel's point is its ray × its z-depth) in the body frame of a
    vehicle pitched up by ``pitch`` rad."""
    rays = cam.pixel_rays().reshape(-1, 3).astype(np.float64)
    return rays @ camera_to_world(0.0, pitch, cam.tilt_down_deg).T


def wall_depth(
    distance_m: float, cam: CameraConfig = CAM, pitch: float = 0.0, top_m: float = math.inf
) -> np.ndarray:
    """Z-depth of a vertical wall ``distance_m`` ahead of the camera, up to ``top_m`` above it
    (far where it is not), seen with the nose pitched up by ``pitch`` rad."""
    rays = _body_rays(cam, pitch)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(rays[:, 0] > 0, distance_m / rays[:, 0], cam.max_range_m)
    depth[rays[:, 2] * depth > top_m] = cam.max_range_m
    return np.minimum(depth, cam.max_range_m).reshape(cam.height, cam.width).astype(np.float32)


def side_wall_depth(offset_m: float, cam: CameraConfig = CAM) -> np.ndarray:
    """Z-depth of a vertical wall along the track ``offset_m`` to the left of the camera."""
    rays = _body_rays(cam)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(rays[:, 1] > 0, offset_m / rays[:, 1], cam.max_range_m)
    return np.minimum(depth, cam.max_range_m).reshape(cam.height, cam.width).astype(np.float32)


def _shield(**kw) -> Shield:
    return Shield(ShieldConfig(camera=CAM, **kw))


def test_thresholds_follow_from_the_vehicle():
    s = _shield()
    assert s.required_m(0.5, 1.0) == pytest.approx(1.0 + 0.5 + 0.5)  # run + brake + margin
    assert s.required_m(0.5, 0.0) == pytest.approx(0.5 + 0.5)
    assert s.clear_m == pytest.approx(3.0)


def test_far_wall_passes_near_wall_slows_close_wall_stops_and_turns():
    s = _shield(camera_memory_periods=0)  # the walls below come and go at once: no memory
    a = Action(3, 2)
    assert s.filter(a, depth=wall_depth(10.0)) is a and s.interventions == 0
    slow = s.filter(a, depth=wall_depth(1.7))
    assert slow == Action(3, 2, 0.5) and s.interventions == 1
    s.reset()
    out = s.filter(a, depth=wall_depth(0.8), pitch=math.radians(10))
    assert out.surge == 0.0 and out.yaw_class in (0, 6) and s.state == "turn"
    assert out.pitch_class > 3  # levels the nose (pitch down)
    assert s.interventions == 1
    assert s.filter(a, depth=wall_depth(0.8)).yaw_class == out.yaw_class  # keeps its side
    back = s.filter(a, depth=wall_depth(10.0))
    assert back == a and s.state == "pass" and s.interventions == 1


def test_camera_clearance_allows_for_a_depth_net_that_reads_walls_too_far():
    a = Action(3, 2)
    trusting, wary = _shield(depth_factor=1.0), _shield()
    assert trusting.filter(a, depth=wall_depth(2.2)) is a  # 2.2 m fits cruise's 2.0 m
    assert wary.filter(a, depth=wall_depth(2.2)) == Action(3, 2, 0.5)  # 1.76 m: slow down
    fresh = _shield()  # the sonar's range is not divided: 2.2 m fits cruise
    assert fresh.filter(a, depth=wall_depth(10.0), sonar_m=2.2) is a


def test_a_wall_alongside_read_too_far_may_be_in_the_corridor():
    # read 0.6 m to the left, outside the 0.5 m half-width; a quarter too far, it is 0.48 m
    a, depth = Action(3, 2), side_wall_depth(0.6)
    assert _shield(depth_factor=1.0).filter(a, depth=depth) is a
    wary = _shield()
    assert wary.filter(a, depth=depth).surge == 0.0 and wary.state == "turn"
    assert _shield().filter(a, depth=side_wall_depth(0.7)) is a  # 0.56 m: clear of it


def test_a_nose_up_vehicle_held_level_by_the_surface_still_sees_the_wall_ahead():
    # pitched up 30° just under the surface (the wall's top): the body axis passes over the
    # wall, but the depth limit holds the vehicle level, into it (the survey's pitch envelope
    # opened, so the pitch command passes as it is)
    a, nose = Action(3, 2), math.radians(30)
    shield = partial(_shield, max_pitch_deg=80.0)
    depth = wall_depth(2.0, pitch=nose, top_m=0.1)
    assert shield().filter(a, depth=depth) is a  # attitude unknown: the body axis only
    assert shield().filter(a, depth=depth, pitch=nose) == Action(3, 2, 0.5)  # 1.6 m: slow
    # the level corridor's memory is carried level: read at 3.2 m (2.56 m after the factor),
    # then too far, it is 1.56 m away
    s = shield()
    assert s.filter(a, depth=wall_depth(3.2, pitch=nose, top_m=0.1), pitch=nose) is a
    far = wall_depth(6.0, pitch=nose, top_m=0.1)
    assert s.filter(a, depth=far, pitch=nose) == Action(3, 2, 0.5)
    # the factor brings the points nearer in the level frame, keeping their height: the wall's
    # top, read at 6 m, stays in the level band (at 4.8 m), remembered 3.8, 2.8 and 1.8 m away
    s, far = shield(), wall_depth(10.0, pitch=nose, top_m=0.1)
    assert s.filter(a, depth=wall_depth(6.0, pitch=nose, top_m=0.1), pitch=nose) is a
    assert [s.filter(a, depth=far, pitch=nose) for _ in range(3)] == [a, a, Action(3, 2, 0.5)]


def test_the_survey_pitch_envelope_cuts_a_command_beyond_it_or_levels_the_vehicle():
    s = _shield()
    open_water = wall_depth(30.0)
    assert s.filter(Action(3, 2), depth=open_water, pitch=math.radians(5)) == Action(3, 2)
    assert s.filter(Action(3, 1), depth=open_water, pitch=math.radians(5)) == Action(3, 2)  # →10°
    assert s.interventions == 1
    assert s.filter(Action(3, 2), depth=open_water, pitch=math.radians(25)) == Action(3, 6)  # level
    assert s.filter(Action(3, 5), depth=open_water, pitch=math.radians(-10)) == Action(3, 3)
    assert s.filter(Action(3, 0), depth=open_water) == Action(3, 0)  # attitude unknown
    wide = _shield(max_pitch_deg=30.0)
    assert wide.filter(Action(3, 0), depth=open_water, pitch=math.radians(10)) == Action(3, 0)
    for bad in (-1.0, 90.0, float("nan"), True):
        with pytest.raises(UivnavError, match="max_pitch_deg"):
            ShieldConfig(max_pitch_deg=bad)


def test_a_wall_read_nearer_earlier_is_remembered_as_the_vehicle_closes_in():
    a = Action(3, 2)
    for periods, expected in ((0, a), (3, Action(3, 2, 0.5))):
        s = _shield(camera_memory_periods=periods)
        assert s.filter(a, depth=wall_depth(3.2)) is a  # 2.56 m after the factor: cruise
        # a cruise period (1 m) later the net, the wall filling the view, reads it at 6 m;
        # remembered (as near as the factor allows), it is 1.56 m away: slow down
        assert s.filter(a, depth=wall_depth(6.0)) == expected


def test_remembered_camera_points_are_forgotten_after_their_periods():
    s = _shield(camera_memory_periods=2)
    stop = Action(3, 3, 0.0)
    s.filter(stop, depth=wall_depth(1.0))
    assert s.state == "turn"
    states = []
    for _ in range(4):  # turning in place; the net no longer sees the wall
        s.filter(stop, depth=wall_depth(10.0))
        states.append(s.state)
    assert states[:2] == ["turn", "turn"] and states[-1] == "pass"  # remembered, then forgotten


def test_no_free_bearing_stops_and_holds():
    s = _shield()
    outs = [s.filter(Action(3, 3), depth=wall_depth(0.8)) for _ in range(30)]
    assert all(o.surge == 0.0 for o in outs)
    assert outs[23].yaw_class != 3 and outs[24] == STOP and outs[-1] == STOP
    assert s.state == "hold" and s.interventions == 1


def test_sonar_alone_triggers_and_bad_readings_are_counted():
    s = _shield()
    for bad in (math.nan, -1.0, 0.1, 500.0, "x"):
        assert s.filter(Action(3, 3), sonar_m=bad) == Action(3, 3)
    assert s.bad_sonar == 5 and s.sensors == "camera"
    assert s.filter(Action(3, 3), sonar_m=math.inf) == Action(3, 3)
    assert s.sensors == "camera+sonar"
    assert s.filter(Action(3, 3), sonar_m=0.9).surge == 0.0


def test_silent_sonar_falls_back_to_camera_with_a_warning(caplog):
    s = _shield(sonar_timeout_periods=3)
    assert s.filter(Action(3, 3), sonar_m=math.inf) == Action(3, 3)  # answers: no target
    with caplog.at_level(logging.WARNING, logger="uivnav.policy.shield"):
        for _ in range(3):
            s.filter(Action(3, 3), depth=wall_depth(10.0))
    assert s.sonar_silent and s.sensors == "camera"
    assert "camera only" in caplog.text
    assert s.filter(Action(3, 3), depth=wall_depth(10.0)) == Action(3, 3)


def test_missed_reading_is_dead_reckoned_from_the_last():
    s = _shield()
    assert s.filter(Action(3, 3), sonar_m=2.6) == Action(3, 3)  # cruise: 1 m flown
    assert s.filter(Action(3, 3), sonar_m=None).surge < 1.0  # 1.6 m left: slow


def _turns_after_echo(memory_periods: int) -> int:
    s = _shield(echo_memory_periods=memory_periods)
    assert s.filter(Action(3, 3), sonar_m=0.8).yaw_class == 6  # stop, turn left in place
    for turns in range(24):  # the beam has left the wall: no echo from now on
        out = s.filter(Action(3, 3), sonar_m=math.inf)
        if s.state == "pass":
            return turns
        assert out.yaw_class == 6 and out.surge == 0.0
    raise AssertionError("never handed back")


def test_echoes_swept_while_turning_are_remembered():
    remembered, forgotten = _turns_after_echo(12), _turns_after_echo(1)
    assert forgotten <= 1 < remembered < 12  # kept turning until the wall left the corridor


def test_a_fresh_reading_clears_remembered_echoes_in_its_beams_core():
    # nose down, the sonar echoed off the seabed 4 m ahead; level again, it finds nothing there:
    # the remembered echo, carried 1 m a period, must not reach the corridor
    a = Action(3, 3)
    s = _shield()
    assert s.filter(a, sonar_m=4.0) is a
    assert s.filter(a, sonar_m=None) is a  # a dropout clears nothing (3 m dead-reckoned)
    assert len(s._echoes) == 1
    assert [s.filter(a, sonar_m=math.inf) for _ in range(5)] == [a] * 5
    assert len(s._echoes) == 0
    edge = _shield()  # an echo 12° off the axis, near the beam's edge, is kept
    edge._echoes = np.array([[2.0, 2.0 * math.tan(math.radians(12)), 0.0]])
    edge.filter(Action(3, 3, 0.0), sonar_m=math.inf)
    assert len(edge._echoes) == 1


@pytest.mark.parametrize(
    "kw",
    [
        {"margin_m": math.nan},
        {"min_pixels": 0},
        {"half_width_m": -1},
        {"depth_factor": 0.8},
        {"depth_factor": math.nan},
        {"camera_memory_periods": -1},
        {"camera_memory_periods": 1.5},
    ],
)
def test_config_rejects_bad_values(kw):
    with pytest.raises(UivnavError, match="shield"):
        ShieldConfig(**kw)


def test_navigator_consults_its_shield(tmp_path):
    import torch

    from uivnav.policy.model import PolicyConfig, PolicyMeta, PolicyNet
    from uivnav.policy.navigator import Navigator
    from uivnav.policy.onnx_policy import export_onnx

    torch.manual_seed(0)
    model = PolicyNet(PolicyConfig(height=H, width=W)).eval()
    policy = export_onnx(model, PolicyMeta(model.config), tmp_path / "p.onnx")
    cam = CameraConfig(W * 2, H * 2)
    depth = wall_depth(0.8, cam)

    class Fixed:
        def predict(self, rgb):
            return depth, np.zeros(depth.shape, np.uint8)

    nav = Navigator(Fixed(), policy, shield=Shield(ShieldConfig(camera=cam)))
    rgb = np.zeros((H * 2, W * 2, 3), np.uint8)
    assert nav.act(rgb).surge == 0.0 and nav.last_depth.shape == depth.shape
    assert nav.shield.interventions == 1
    nav.reset()
    assert nav.shield.interventions == 0 and nav.shield.state == "pass"
    bare = Navigator(Fixed(), policy)
    assert bare.act(rgb).surge == 1.0
