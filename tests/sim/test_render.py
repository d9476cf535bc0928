import math

import numpy as np
import pytest
from PIL import Image

from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig, camera_to_world
from uivnav.sim.optics import WATER_TYPES, WaterType, random_water, water_type
from uivnav.sim.render import Frame, Renderer, build_scene, save_frame, topdown_image
from uivnav.sim.scenarios import generate_site
from uivnav.sim.vehicle import Pose
from uivnav.sim.world import OBSTACLE, OOI, SiteMap, StartPose

TINY = CameraConfig(width=32, height=24)


def _flat_site(size=(200, 200), res=0.1) -> SiteMap:
    return SiteMap("flat", np.zeros(size, np.uint8), res, start=StartPose(1.0, 1.0, 0.0, 5.0))


def _wall_site() -> SiteMap:
    """10 m × 10 m at 0.1 m; an obstacle wall over x ≥ 6 m."""
    classes = np.zeros((100, 100), np.uint8)
    classes[:, 60:] = OBSTACLE
    return SiteMap("wall", classes, 0.1, start=StartPose(2.0, 5.0, 0.0, 2.0))


@pytest.fixture(scope="module")
def flat_renderer() -> Renderer:
    return Renderer(_flat_site(), TINY)


def test_flat_seabed_depth_matches_the_analytic_value():
    h = 5.0
    cam = CameraConfig()  # 160×120, tilt 30° down
    frame = Renderer(_flat_site(), cam).render(Pose(5.0, 10.0, h, 0.0, 0.0))
    rot = camera_to_world(0.0, 0.0, cam.tilt_down_deg)
    rays = cam.pixel_rays()
    r, c = cam.height // 2, cam.width // 2
    for rr, cc in ((r - 1, c - 1), (r - 1, c), (r, c - 1), (r, c)):
        dz = (rot @ rays[rr, cc])[2]
        # z-depth of a ray with camera-frame z = 1 that meets z = 0 (sand ripples are ±1 cm)
        assert frame.depth[rr, cc] == pytest.approx(h / -dz, rel=0.01)
    centre = frame.depth[r - 1 : r + 1, c - 1 : c + 1].mean()
    assert centre == pytest.approx(h / math.sin(math.radians(30.0)), rel=0.015)
    assert (frame.seg[r - 1 : r + 1, c - 1 : c + 1] == 0).all()
    assert frame.rgb.dtype == np.uint8 and frame.rgb.shape == (120, 160, 3)


def test_wall_ahead_is_an_obstacle_at_the_exact_depth():
    site = _wall_site()
    cam = CameraConfig(width=32, height=24, tilt_down_deg=0.0)
    pose = Pose(3.0, 5.0, 2.0, 0.0, 0.0)  # level camera 3 m west of the wall at x = 6 m
    frame = Renderer(site, cam).render(pose)
    r, c = cam.height // 2, cam.width // 2
    assert frame.seg[r, c] == OBSTACLE
    rot = camera_to_world(0.0, 0.0, 0.0)
    dx = (rot @ cam.pixel_rays()[r, c])[0]
    assert frame.depth[r, c] == pytest.approx(3.0 / dx, abs=1e-3)
    # the whole centre band of the image sees the wall
    assert (frame.seg[r - 2 : r + 2, :] == OBSTACLE).all()


def test_block_skipping_finds_what_a_plain_fine_march_finds():
    """The max-pyramid only skips space: with it disabled (every block 'too high') the kernel
    marches every fine step, and the images agree but where the two step phases sample a
    feature thinner than a step differently (a corner a ray clips, a grazing shell)."""
    site = generate_site(np.random.default_rng(3), size_m=(20.0, 15.0))  # shells, obstacles
    cam = CameraConfig(width=64, height=48)
    fast, plain = Renderer(site, cam, seed=1), Renderer(site, cam, seed=1)
    plain.scene.levels[...] = 1e3
    rng = np.random.default_rng(0)
    err, seg_differs = [], []
    for _ in range(12):
        x, y = rng.uniform(2, 18), rng.uniform(2, 13)
        z = float(site.surface_height(x, y)) + rng.uniform(0.5, 6.0)
        pose = Pose(x, y, z, rng.uniform(-math.pi, math.pi), rng.uniform(-0.4, 0.3))
        a, b = fast.render(pose), plain.render(pose)
        err.append(np.abs(a.depth - b.depth).ravel())
        seg_differs.append((a.seg != b.seg).ravel())
    err = np.concatenate(err)
    assert np.median(err) < 1e-3
    assert np.mean(err > 0.05) < 0.02 and np.mean(err > 0.5) < 0.005
    assert np.mean(np.concatenate(seg_differs)) < 0.005


def test_ooi_cells_are_segmented_as_ooi():
    classes = np.zeros((100, 100), np.uint8)
    classes[:, 50:] = OOI  # x ≥ 5 m
    site = SiteMap("half", classes, 0.1, ooi="rock", start=StartPose(1.0, 5.0, 0.0, 4.0))
    frame = Renderer(site, TINY).render(Pose(1.0, 5.0, 4.0, 0.0, 0.0))
    # the lowest row sees sand near the vehicle, the middle of the image the rock reef beyond
    # 5 m (the outer columns there look past the 10 m wide site: sand again)
    assert (frame.seg[-1] == 0).all()
    assert (frame.seg[12, 8:24] == OOI).all()


def test_render_is_deterministic_and_noise_needs_an_rng(flat_renderer):
    pose = Pose(5.0, 10.0, 4.0, 0.3, -0.1)
    a, b = flat_renderer.render(pose), flat_renderer.render(pose)
    for x, y in ((a.rgb, b.rgb), (a.depth, b.depth), (a.seg, b.seg)):
        np.testing.assert_array_equal(x, y)
    n1 = flat_renderer.render(pose, np.random.default_rng(7))
    n2 = flat_renderer.render(pose, np.random.default_rng(7))
    n3 = flat_renderer.render(pose, np.random.default_rng(8))
    np.testing.assert_array_equal(n1.rgb, n2.rgb)
    assert not np.array_equal(n1.rgb, n3.rgb)
    assert not np.array_equal(n1.rgb, a.rgb)
    np.testing.assert_array_equal(n1.depth, a.depth)  # noise touches RGB only
    np.testing.assert_array_equal(n1.seg, a.seg)


def test_same_seed_same_scene_other_seed_other_scene():
    site = _flat_site((40, 40))
    a, b, c = build_scene(site, 3), build_scene(site, 3), build_scene(site, 4)
    np.testing.assert_array_equal(a.cells, b.cells)
    assert not np.array_equal(a.cells["h"], c.cells["h"])
    assert not np.array_equal(a.cells["rgba"], c.cells["rgba"])


def test_depth_is_clipped_to_the_range_and_sky_is_water(flat_renderer):
    frame = flat_renderer.render(Pose(5.0, 10.0, 5.0, 0.0, math.radians(30.0)))  # level camera
    assert frame.depth.max() <= TINY.max_range_m
    assert (frame.depth[0] == TINY.max_range_m).all() and (frame.seg[0] == 0).all()
    b_inf = np.array(flat_renderer.water.b_inf)
    top = frame.rgb[0].mean(axis=0)
    assert np.argmax(top) == np.argmax(b_inf)  # the background has the veiling light's hue


def test_rgb_depends_on_the_water_type(flat_renderer):
    pose = Pose(5.0, 10.0, 5.0, 0.0, 0.0)
    flat_renderer.water = "ocean_I"
    clear = flat_renderer.render(pose).rgb.astype(float)
    flat_renderer.water = "coastal_7C"
    turbid = flat_renderer.render(pose).rgb.astype(float)
    flat_renderer.water = "coastal_1C"
    assert np.abs(clear - turbid).mean() > 10.0
    # the turbid water hides the seabed: less contrast in the image
    assert turbid.std() < clear.std()


def test_red_falls_off_faster_than_green_and_blue_with_range():
    site = _flat_site()
    renderer = Renderer(site, CameraConfig(width=32, height=48, tilt_down_deg=10.0), "ocean_III")
    frame = renderer.render(Pose(10.0, 10.0, 2.0, 0.0, 0.0))
    rgb = frame.rgb.astype(float)
    near = frame.depth < 4.0
    far = (frame.depth > 9.0) & (frame.depth < 14.0)
    assert near.sum() > 20 and far.sum() > 20
    share = rgb / rgb.sum(axis=-1, keepdims=True)
    kept = share[far].mean(axis=0) / share[near].mean(axis=0)  # far/near share per channel
    assert kept[0] < 0.8  # red fades with range...
    assert kept[0] < kept[1] and kept[0] < kept[2]  # ...faster than green and blue


def test_the_seabed_continues_off_the_site(flat_renderer):
    # at the west edge looking west: the lower rows still hit (sand) beyond the site
    frame = flat_renderer.render(Pose(0.5, 10.0, 3.0, math.pi, 0.0))
    assert (frame.depth[-4:] < TINY.max_range_m).all()
    assert (frame.seg == 0).all()


def test_water_presets_and_random_water():
    assert len(WATER_TYPES) >= 5
    with pytest.raises(UivnavError, match="unknown water type 'milk'"):
        water_type("milk")
    with pytest.raises(UivnavError, match="b_inf"):
        WaterType("bad", (0.1,) * 3, (0.1,) * 3, (1.5, 0.1, 0.1), (0.1,) * 3)
    a = random_water(np.random.default_rng(1))
    b = random_water(np.random.default_rng(1))
    c = random_water(np.random.default_rng(2))
    assert a == b and a != c
    kd = np.array([w.k_d for w in WATER_TYPES.values()])
    assert (kd.min(axis=0) * 0.85 <= np.array(a.k_d)).all()
    assert (np.array(a.k_d) <= kd.max(axis=0) * 1.15).all()


def test_topdown_map_is_north_up_and_coloured():
    classes = np.zeros((20, 30), np.uint8)
    classes[0, 0] = OBSTACLE  # north-west corner
    classes[-1, -1] = OOI  # south-east corner
    site = SiteMap("td", classes, 0.5, start=StartPose(5.0, 5.0))
    img = topdown_image(site, scale=2)
    assert img.shape == (40, 60, 3) and img.dtype == np.uint8
    nw, se, sand = img[0, 0].astype(int), img[-1, -1].astype(int), img[20, 30].astype(int)
    assert nw[0] > nw[1] + 50  # obstacle: red
    assert se.sum() < sand.sum() - 100  # oyster reef: darker than sand
    with pytest.raises(UivnavError):
        topdown_image(site, scale=0)


def test_save_frame_writes_design_md_formats(tmp_path):
    depth = np.full((4, 5), 2.5, np.float32)
    frame = Frame(np.zeros((4, 5, 3), np.uint8), depth, np.full((4, 5), 2, np.uint8))
    paths = save_frame(frame, tmp_path, "000007")
    assert [p.relative_to(tmp_path).as_posix() for p in paths] == [
        "rgb/000007.png",
        "depth/000007.png",
        "seg/000007.png",
    ]
    d = np.asarray(Image.open(tmp_path / "depth" / "000007.png"))
    assert d.dtype == np.uint16 and (d == 2500).all()
    s = Image.open(tmp_path / "seg" / "000007.png")
    assert s.mode == "L" and (np.asarray(s) == 2).all()


def test_bad_renderer_settings_are_rejected():
    with pytest.raises(UivnavError, match="white_balance"):
        Renderer(_flat_site((20, 20)), TINY, white_balance=2.0)


def test_render_cli_writes_frames_and_a_topdown_map(tmp_path, half_ooi_site):
    from uivnav.cli import main
    from uivnav.sim.world import save_site

    world = save_site(half_ooi_site, tmp_path / "site")
    out = tmp_path / "out"
    args = ["render", "--world", str(world), "--out", str(out), "--frames", "2"]
    assert main([*args, "--width", "32", "--height", "24", "--water", "coastal_3C"]) == 0
    for sub in ("rgb", "depth", "seg", "panel"):
        assert sorted(p.name for p in (out / sub).iterdir()) == ["000000.png", "000001.png"]
    assert np.asarray(Image.open(out / "depth" / "000001.png")).dtype == np.uint16
    assert Image.open(out / "topdown.png").size == (40 * 4, 20 * 4)  # 4 px per 0.5 m cell


def test_render_cli_bad_input_is_a_one_line_error(tmp_path, capsys):
    from uivnav.cli import main

    assert main(["render", "--scenario", "nowhere", "--out", str(tmp_path)]) == 2
    assert "unknown scenario 'nowhere'" in capsys.readouterr().err
    args = ["render", "--scenario", "pool", "--out", str(tmp_path)]
    assert main([*args, "--start", "1,2"]) == 2
    assert "--start must be X,Y,HEADING,ALT" in capsys.readouterr().err
    assert main([*args, "--frames", "0"]) == 2
    assert "frames must be" in capsys.readouterr().err


def test_bench_render_cli_writes_json(tmp_path, capsys):
    import json

    from uivnav.cli import main

    path = tmp_path / "render.json"
    args = ["bench", "render", "--frames", "10", "--warmup", "1", "--width", "32", "--height", "24"]
    assert main([*args, "--json", str(path)]) == 0
    res = json.loads(path.read_text())
    assert {"render_fps", "width", "height", "frames"} <= set(res)
    assert res["render_fps"] > 0 and (res["width"], res["height"], res["frames"]) == (32, 24, 10)
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == res


def test_sensor_noise_is_zero_mean_unit_variance_and_independent():
    from numba import njit

    from uivnav.sim.render import _encode, _noise_sums

    @njit
    def draws(seed, n):  # value 0.25 → 0.5 after gamma 2, so ±σ·z stays inside 0..255
        out = np.empty((n, 3))
        for i in range(n):
            sums = _noise_sums(seed, i)
            for k in range(3):
                out[i, k] = _encode(0.25, 1.0, 0.1, sums, k)
        return out

    z = (draws(np.uint64(12345), 200_000) + 0.5 - 128.0) / 25.5  # back to unit noise
    assert np.abs(z.mean(axis=0)).max() < 0.01
    assert np.abs(z.var(axis=0) - 1.0).max() < 0.02
    corr = np.corrcoef(np.hstack([z[:-1], z[1:]]).T)  # 3 channels, then the next pixel's
    assert np.abs(corr - np.eye(6))[:3].max() < 0.01
    with pytest.raises(UivnavError, match="not finite"):
        Renderer(SiteMap("s", np.zeros((10, 10), np.uint8), 1.0)).render(
            Pose(5.0, 5.0, math.nan, 0.0, 0.0)
        )


def test_gallery_pictures_are_what_their_commands_render(tmp_path):
    """Each PNG of docs/gallery is re-rendered by the command its README gives for it."""
    import re
    import shlex
    from pathlib import Path

    from uivnav.cli import main

    gallery = Path(__file__).parents[2] / "docs" / "gallery"
    rows = re.findall(
        r"^\| `(\w+\.png)` \| `uivnav (render [^`]+)` \|$",
        (gallery / "README.md").read_text(),
        re.M,
    )
    assert len(rows) == 5
    for name, command in rows:
        args, out = shlex.split(command), tmp_path / Path(name).stem
        args[args.index("--out") + 1] = str(out)
        assert main(args) == 0
        made = np.asarray(Image.open(out / "panel" / "000000.png"), np.int16)
        shipped = np.asarray(Image.open(gallery / name), np.int16)
        assert made.shape == shipped.shape, name
        assert np.abs(made - shipped).mean() < 0.5, f"{name} is stale: rerun its command"
