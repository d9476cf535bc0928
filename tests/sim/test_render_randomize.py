"""Domain randomization of the renderer (issue #23): seeded, off by default, valid draws."""

import math

import numpy as np
import pytest

from uivnav.sim.camera import CameraConfig, apply_camera_response, draw_camera_response
from uivnav.sim.optics import WaterType, randomized_water
from uivnav.sim.render import Renderer, add_vehicle_light, draw_vehicle_light
from uivnav.sim.render_scene import (
    AMBIENT,
    SUN,
    _shading,
    build_scene,
    draw_scene_randomization,
)
from uivnav.sim.scenarios import generate_site
from uivnav.sim.vehicle import Pose

CAM = CameraConfig(width=64, height=48)


@pytest.fixture(scope="module")
def site():
    return generate_site(np.random.default_rng(3), size_m=(12.0, 9.0))


def _pose(site) -> Pose:
    x, y = site.width_m / 2, site.height_m / 2
    return Pose(x, y, float(site.surface_height(x, y)) + 3.0, 0.7, 0.0)


def _render(site, params=None, water="coastal_1C"):
    renderer = Renderer(site, CAM, water, seed=5)
    if params is not None:
        renderer.randomize(params)
    return renderer.render(_pose(site))


def test_default_rendering_is_untouched_by_a_randomized_renderer(site):
    before = _render(site)
    _render(site, draw_scene_randomization(np.random.default_rng(1)))  # another renderer
    after = _render(site)
    for key in ("rgb", "depth", "seg"):
        assert np.array_equal(getattr(before, key), getattr(after, key))
    h = build_scene(site, 5).cells["h"]
    assert np.array_equal(_shading(h, 0.05, False), _shading(h, 0.05, False, SUN, AMBIENT))


def test_scene_randomization_is_seeded(site):
    a = draw_scene_randomization(np.random.default_rng(1))
    assert a == draw_scene_randomization(np.random.default_rng(1))
    b = draw_scene_randomization(np.random.default_rng(2))
    assert a != b
    fa, fa2, fb = _render(site, a), _render(site, dict(a)), _render(site, b)
    assert np.array_equal(fa.rgb, fa2.rgb)
    assert not np.array_equal(fa.rgb, fb.rgb)
    plain = _render(site)
    assert np.array_equal(fa.depth, plain.depth) and np.array_equal(fa.seg, plain.seg)
    assert not np.array_equal(fa.rgb, plain.rgb)  # appearance changes, geometry does not


def test_randomized_water_spans_clear_to_turbid():
    waters = [randomized_water(np.random.default_rng(s)) for s in range(60)]
    assert all(isinstance(w, WaterType) for w in waters)
    beta = np.array([w.beta_d for w in waters])
    assert beta.min() < 0.03 and beta.max() > 0.5
    ratio = beta[:, 0] / beta[:, 2]
    assert ratio.min() < 0.7 and ratio.max() > 1.5  # casts of every colour, not only blue-green
    assert randomized_water(np.random.default_rng(4)) == randomized_water(np.random.default_rng(4))


def test_camera_response_is_seeded_and_keeps_the_image_format():
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    p = draw_camera_response(np.random.default_rng(9))
    assert p == draw_camera_response(np.random.default_rng(9))
    out = apply_camera_response(rgb, p)
    assert out.dtype == np.uint8 and out.shape == rgb.shape
    assert np.array_equal(out, apply_camera_response(rgb, p))
    jpeg = apply_camera_response(rgb, {**p, "jpeg_quality": 20, "blur_px": 1.0})
    assert not np.array_equal(jpeg, out)
    assert all(math.isfinite(v) for v in p.values())


def test_vehicle_light_brightens_near_surfaces_only_when_on(site):
    frame = _render(site)
    water = randomized_water(np.random.default_rng(1))
    off = {**draw_vehicle_light(np.random.default_rng(0)), "lamp_power": 0.0}
    assert np.array_equal(add_vehicle_light(frame.rgb, frame.depth, CAM, water, off), frame.rgb)
    lit = add_vehicle_light(frame.rgb, frame.depth, CAM, water, {**off, "lamp_power": 20.0})
    assert lit.astype(int).sum() > frame.rgb.astype(int).sum()
