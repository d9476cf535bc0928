"""A validation set from an independent renderer: Blender Cycles (``bpy``), scenes as code.

The frames are for validation and model selection only, never for training: they show whether
the nets learned reefs or only our renderer (docs/perception/README.md). Each scene is drawn from
``default_rng([seed, scene, 303])``: a sand floor (pale pool floor to dark mud, rippled), one to
three oyster-shell beds (a few hundred flattened shells each, pale or dark), pillars and blocks
(obstacles), a homogeneous water volume from clear to turbid (per-channel absorption plus
forward scatter) and pool-like light (a sun at a random elevation, area lights above, in turbid
water a vehicle lamp). Frame ``j`` of a scene looks at one of its beds or obstacles from 2–9 m
(``default_rng([seed, scene, 404, j])``).

Ground truth is cast, not rendered: every pixel centre's ray is cast through the scene
(``Scene.ray_cast``) with the camera's own projection, giving z-depth in metres (no hit or
beyond ``max_range_m``: the maximum range) and the hit object's class (docs/design.md: 0 sand,
1 OOI, 2 obstacle). The folder is written to a temporary sibling and renamed when complete, so
an interrupted run leaves nothing half-written at ``out``.

``bpy`` (Blender as a Python module) is optional: ``pip install --no-deps bpy==5.0.1``
(docs/perception/README.md says why ``--no-deps``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uivnav.errors import UivnavError, require_seed
from uivnav.files import atomic_folder
from uivnav.io.frames import append_frames
from uivnav.io.images import read_rgb
from uivnav.io.layout import make_folders, write_frame

BPY_VERSION = "5.0.1"
CLASS_KEY = "uivnav_class"  # custom property: the seg class of an object
SAND, OOI, OBSTACLE = 0, 1, 2
WATER = -1  # the water volume: rays pass through it
WATER_DEPTH_M = 10.0
WATER_HALF_M = 45.0
BLENDER_SEED_MAX = 2**21 - 1  # Cycles' seed, seed × 1000 + scene, is a 32-bit int


@dataclass(frozen=True)
class BlenderConfig:
    """``uivnav dataset --blender``: ``scenes`` × ``frames`` Cycles frames into ``out``."""

    out: str = "data/blender_val"  # dataset folder
    scenes: int = 8  # Blender scenes
    frames: int = 12  # per scene
    seed: int = 0  # scene seed
    width: int = 160  # image width, px
    height: int = 120  # image height, px
    samples: int = 16  # Cycles path-tracing samples per pixel
    hfov_deg: float = 80.0  # as the simulator's camera (sim/camera.py)
    tilt_down_deg: float = 30.0  # camera tilt below horizontal, deg
    max_range_m: float = 20.0  # depth clip range, m
    threads: int = 2  # Blender render threads
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        require_seed(self.seed, top=BLENDER_SEED_MAX)
        if not (1 <= self.scenes <= 1000 and 1 <= self.frames <= 10000):
            raise UivnavError(
                f"scenes must be 1..1000 and frames 1..10000, got {self.scenes} and {self.frames}"
            )
        if not (8 <= self.width <= 4096 and 8 <= self.height <= 4096):
            raise UivnavError(f"image size must be 8..4096 px, got {self.width}×{self.height}")
        if not 1 <= self.samples <= 4096:
            raise UivnavError(f"samples must be 1..4096, got {self.samples}")
        if not (math.isfinite(self.hfov_deg) and 10 <= self.hfov_deg <= 150):
            raise UivnavError(f"hfov_deg must be in [10, 150], got {self.hfov_deg}")
        if not (math.isfinite(self.tilt_down_deg) and -90 <= self.tilt_down_deg <= 90):
            raise UivnavError(f"tilt_down_deg must be in [-90, 90], got {self.tilt_down_deg}")
        if not (math.isfinite(self.max_range_m) and 0 < self.max_range_m <= 60):
            raise UivnavError(f"max_range_m must be in (0, 60], got {self.max_range_m}")
        if self.threads < 1:
            raise UivnavError(f"threads must be ≥ 1, got {self.threads}")


@dataclass(frozen=True)
class SceneSpec:
    """One drawn scene: everything :func:`build_scene` needs, recorded per frame in frames.csv."""

    name: str
    sand_rgb: tuple[float, float, float]
    shell_rgb: tuple[float, float, float]
    beds: tuple[tuple[float, float, float, float], ...]  # centre x, y, half-axes a, b (m)
    pillars: tuple[tuple[float, float, float], ...]  # x, y, radius (m)
    blocks: tuple[tuple[float, float, float], ...]  # x, y, half-size (m)
    absorption_rgb: tuple[float, float, float]  # per metre
    scatter: float  # per metre
    sun_elevation_deg: float
    sun_strength: float
    lamp: bool  # a vehicle lamp beside the camera


def _bpy():
    try:
        import bpy
    except ImportError:
        raise UivnavError(
            f"the Blender validation set needs bpy: pip install --no-deps bpy=={BPY_VERSION}"
        ) from None
    return bpy


def draw_scene(seed: int, index: int) -> SceneSpec:
    """Scene ``index``: floor, beds, obstacles, water and light drawn from its own seed."""
    rng = np.random.default_rng([seed, index, 303])
    pale = rng.random() < 0.5
    sand = rng.uniform(0.45, 0.75, 3) if pale else rng.uniform(0.12, 0.3, 3)
    sand = sand * np.array([1.0, 0.95, 0.8])
    shell = rng.uniform(0.05, 0.15, 3) if rng.random() < 0.6 else rng.uniform(0.3, 0.55, 3)
    beds, pillars, blocks = [], [], []
    for _ in range(int(rng.integers(1, 4))):
        cx, cy = rng.uniform(-6, 6, 2)
        beds.append(
            (float(cx), float(cy), float(rng.uniform(1.0, 2.5)), float(rng.uniform(0.8, 2)))
        )

    def free(x, y, r):
        near_bed = any(
            ((x - bx) / (a + r)) ** 2 + ((y - by) / (b + r)) ** 2 < 1 for bx, by, a, b in beds
        )
        near_obs = any(math.hypot(x - px, y - py) < r + pr + 0.5 for px, py, pr in pillars + blocks)
        return not (near_bed or near_obs)

    for kind, n, lo, hi in (
        (pillars, rng.integers(1, 5), 0.15, 0.6),
        (blocks, rng.integers(0, 3), 0.3, 0.8),
    ):
        for _ in range(int(n)):
            for _try in range(30):
                x, y, r = *rng.uniform(-8, 8, 2), rng.uniform(lo, hi)
                if free(x, y, r):
                    kind.append((float(x), float(y), float(r)))
                    break
    turbid = float(rng.uniform(0, 1))
    absorption = np.array([0.35, 0.08, 0.06]) * rng.uniform(0.5, 1.5, 3) * (0.3 + turbid)
    return SceneSpec(
        name=f"blender_s{seed}_{index:03d}",
        sand_rgb=tuple(float(v) for v in sand),
        shell_rgb=tuple(float(v) for v in shell),
        beds=tuple(beds),
        pillars=tuple(pillars),
        blocks=tuple(blocks),
        absorption_rgb=tuple(float(v) for v in absorption),
        scatter=float(0.005 + 0.05 * turbid**2),
        sun_elevation_deg=float(rng.uniform(45, 90)),
        sun_strength=float(rng.uniform(4.0, 8.0)),
        lamp=turbid > 0.6,
    )


def _material(bpy, name: str, rgb, noise_scale: float, roughness: float = 0.9):
    """A diffuse material whose colour varies ±30% with a noise texture (texture without files)."""
    mat = bpy.data.materials.new(name)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = roughness
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = noise_scale
    ramp = nodes.new("ShaderNodeValToRGB")
    lo, hi = (np.asarray(rgb) * 0.7).tolist(), np.minimum(np.asarray(rgb) * 1.3, 1).tolist()
    ramp.color_ramp.elements[0].color = (*lo, 1.0)
    ramp.color_ramp.elements[1].color = (*hi, 1.0)
    links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    bump = nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = 0.3
    links.new(noise.outputs["Fac"], bump.inputs["Height"])
    links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    return mat


def _water(bpy, spec: SceneSpec):
    """Homogeneous water: per-channel absorption plus forward scatter (clear to turbid)."""
    mat = bpy.data.materials.new("water")
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.remove(nodes["Principled BSDF"])
    absorb = nodes.new("ShaderNodeVolumeAbsorption")
    a = np.asarray(spec.absorption_rgb)
    absorb.inputs["Density"].default_value = float(a.max())
    absorb.inputs["Color"].default_value = (*(1.0 - a / a.max()).tolist(), 1.0)
    scatter = nodes.new("ShaderNodeVolumeScatter")
    scatter.inputs["Density"].default_value = spec.scatter
    scatter.inputs["Color"].default_value = (0.6, 0.85, 0.9, 1.0)
    scatter.inputs["Anisotropy"].default_value = 0.6
    add = nodes.new("ShaderNodeAddShader")
    links.new(absorb.outputs[0], add.inputs[0])
    links.new(scatter.outputs[0], add.inputs[1])
    links.new(add.outputs[0], nodes["Material Output"].inputs["Volume"])
    return mat


def _box(half: float, top: float):
    """Vertices and faces of the box [-half, half]² × [-1, top] (outward faces)."""
    v = [[x, y, z] for z in (-1.0, top) for y in (-half, half) for x in (-half, half)]
    f = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    return v, f


def _object(bpy, name, verts, faces, cls: int, mat):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(verts).tolist(), [], np.asarray(faces).tolist())
    mesh.update()
    mesh.materials.append(mat)
    obj = bpy.data.objects.new(name, mesh)
    obj[CLASS_KEY] = cls
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _shell_bed(spec: SceneSpec, rng: np.random.Generator):
    """Vertices and faces of the shells of every bed: flattened, tilted octahedra-like blobs."""
    # a shell: an 8-vertex lens (ring of 6 plus top and bottom), 12 triangles
    ang = np.arange(6) * (math.pi / 3)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(6)], 1)
    base = np.vstack([ring, [[0, 0, 1.0]], [[0, 0, -0.3]]])
    tri = [[i, (i + 1) % 6, 6] for i in range(6)] + [[(i + 1) % 6, i, 7] for i in range(6)]
    verts, faces = [], []
    for bx, by, a, b in spec.beds:
        n = int(160 * a * b)
        r = np.sqrt(rng.random(n))
        t = rng.uniform(0, 2 * math.pi, n)
        xs, ys = bx + a * r * np.cos(t), by + b * r * np.sin(t)
        for x, y in zip(xs, ys, strict=True):
            size = rng.uniform(0.05, 0.11)
            scale = np.array([size * rng.uniform(1.0, 1.8), size, size * rng.uniform(0.25, 0.5)])
            yaw, tilt = rng.uniform(0, 2 * math.pi), rng.uniform(-0.5, 0.5)
            cz, sz, ct, st = math.cos(yaw), math.sin(yaw), math.cos(tilt), math.sin(tilt)
            rot = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array(
                [[1, 0, 0], [0, ct, -st], [0, st, ct]]
            )
            faces.extend((np.asarray(tri) + len(verts) * 8).tolist())
            verts.append(base * scale @ rot.T + [x, y, scale[2] * 0.3])
    return np.vstack(verts), np.asarray(faces)


def build_scene(spec: SceneSpec, cfg: BlenderConfig, seed: int):
    """Replace Blender's scene with ``spec``: geometry, materials, water and lights."""
    bpy = _bpy()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = cfg.samples
    sc.cycles.use_denoising = True
    sc.cycles.denoiser = "OPENIMAGEDENOISE"
    sc.cycles.seed = seed
    sc.cycles.volume_step_rate = 4.0
    sc.render.resolution_x, sc.render.resolution_y = cfg.width, cfg.height
    sc.render.resolution_percentage = 100
    sc.render.threads_mode = "FIXED"
    sc.render.threads = cfg.threads
    sc.render.image_settings.file_format = "PNG"
    sc.render.image_settings.color_mode = "RGB"
    sc.view_settings.view_transform = "Standard"
    rng = np.random.default_rng([seed, 505])

    s = 40.0
    floor = _object(
        bpy, "sand", [[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], [[0, 1, 2, 3]], SAND,
        _material(bpy, "sand", spec.sand_rgb, noise_scale=3.0),
    )  # fmt: skip
    floor.data.polygons[0].use_smooth = False
    shell = _material(bpy, "shell", spec.shell_rgb, 40.0, 0.6)
    _object(bpy, "shells", *_shell_bed(spec, rng), OOI, shell)
    for k, (bx, by, a, b) in enumerate(spec.beds):  # the shell hash under the shells
        t = np.linspace(0, 2 * math.pi, 48, endpoint=False)
        ring = np.stack([bx + a * np.cos(t), by + b * np.sin(t), np.full(48, 0.01)], 1)
        _object(bpy, f"bed{k}", ring, [list(range(48))], OOI, shell)
    concrete = _material(bpy, "concrete", (0.45, 0.45, 0.42), 8.0)
    rock = _material(bpy, "rock", (0.3, 0.27, 0.24), 5.0)
    for k, (x, y, r) in enumerate(spec.pillars):
        bpy.ops.mesh.primitive_cylinder_add(vertices=24, radius=r, depth=8.0, location=(x, y, 4))
        obj = bpy.context.object
        obj.name, obj[CLASS_KEY] = f"pillar{k}", OBSTACLE
        obj.data.materials.append(concrete)
    for k, (x, y, h) in enumerate(spec.blocks):
        bpy.ops.mesh.primitive_cube_add(size=2 * h, location=(x, y, h * 0.8))
        obj = bpy.context.object
        obj.name, obj[CLASS_KEY] = f"block{k}", OBSTACLE
        obj.rotation_euler = (0.0, 0.0, float(rng.uniform(0, math.pi)))
        obj.data.materials.append(rock)

    world = bpy.data.worlds.new("sky")
    sc.world = world
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.5, 0.7, 0.9, 1.0)
    # the water: a box from below the floor to the surface, lit from above through it
    _object(bpy, "water", *_box(WATER_HALF_M, WATER_DEPTH_M), WATER, _water(bpy, spec))

    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = spec.sun_strength
    sun.rotation_euler = (math.radians(90 - spec.sun_elevation_deg), 0.0, 0.7)
    sc.collection.objects.link(sun)
    for k, (x, y) in enumerate(((-5, -5), (5, 5), (-5, 5), (5, -5))):
        lamp = bpy.data.objects.new(f"pool{k}", bpy.data.lights.new(f"pool{k}", "AREA"))
        lamp.data.energy, lamp.data.size = 800.0, 3.0
        lamp.location = (x, y, WATER_DEPTH_M - 0.5)
        sc.collection.objects.link(lamp)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.data.sensor_fit = "HORIZONTAL"
    cam.data.angle = math.radians(cfg.hfov_deg)
    cam.data.clip_end = 200.0
    sc.collection.objects.link(cam)
    sc.camera = cam
    if spec.lamp:
        light = bpy.data.objects.new("vehicle", bpy.data.lights.new("vehicle", "SPOT"))
        light.data.energy, light.data.spot_size = 150.0, math.radians(90)
        light.parent = cam
        light.location = (0.3, -0.2, 0.0)
        sc.collection.objects.link(light)
    return sc, cam


def draw_pose(spec: SceneSpec, seed: int, index: int, frame: int) -> tuple[float, ...]:
    """``(x, y, z, heading, pitch)`` (m, rad) of a frame: 2–9 m from one of the scene's beds
    or obstacles (a bed 7 times in 10), 1.2–4.5 m up, heading at it ±25°, pitch ±10°; never
    inside an obstacle."""
    rng = np.random.default_rng([seed, index, 404, frame])
    obstacles = [(x, y) for x, y, _ in spec.pillars + spec.blocks]
    beds = [(x, y) for x, y, *_ in spec.beds]
    targets = beds if not obstacles or rng.random() < 0.7 else obstacles
    tx, ty = targets[int(rng.integers(len(targets)))]
    for _try in range(50):
        dist, bearing = rng.uniform(2.0, 9.0), rng.uniform(0, 2 * math.pi)
        x, y = tx + dist * math.cos(bearing), ty + dist * math.sin(bearing)
        if all(math.hypot(x - px, y - py) > r + 0.8 for px, py, r in spec.pillars + spec.blocks):
            break
    heading = math.atan2(ty - y, tx - x) + rng.uniform(-0.45, 0.45)
    return x, y, float(rng.uniform(1.2, 4.5)), heading, float(rng.uniform(-0.17, 0.17))


def _pose_camera(cam, pose, tilt_down_deg: float) -> np.ndarray:
    """Place the camera; returns its rotation (3×3, columns: right, up, backward)."""
    import mathutils

    x, y, z, heading, pitch = pose
    elev = pitch - math.radians(tilt_down_deg)
    # Blender cameras look along -Z: pitch the optical axis up by elev from horizontal,
    # then turn it to the heading (0 = +x, counter-clockwise)
    cam.rotation_euler = mathutils.Euler((math.pi / 2 + elev, 0.0, heading - math.pi / 2), "XYZ")
    cam.location = (x, y, z)
    return np.array(cam.rotation_euler.to_matrix())


def cast_truth(scene, cam_rot: np.ndarray, origin, cfg: BlenderConfig):
    """Z-depth (m) and class per pixel centre by casting the camera's rays through the scene."""
    bpy = _bpy()
    f = (cfg.width / 2) / math.tan(math.radians(cfg.hfov_deg) / 2)
    u = (np.arange(cfg.width) + 0.5 - cfg.width / 2) / f
    v = -(np.arange(cfg.height) + 0.5 - cfg.height / 2) / f
    uu, vv = np.meshgrid(u, v)
    local = np.stack([uu, vv, -np.ones_like(uu)], -1)  # z-component -1: depth = -local z × t
    dirs = local @ cam_rot.T
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depth = np.full((cfg.height, cfg.width), cfg.max_range_m, np.float32)
    seg = np.zeros((cfg.height, cfg.width), np.uint8)
    o = np.asarray(origin, float)
    forward = -cam_rot[:, 2]
    for r in range(cfg.height):
        for c in range(cfg.width):
            start, d = o, dirs[r, c].tolist()
            for _pass in range(3):  # through the water box's faces
                hit, loc, _n, _i, obj, _m = scene.ray_cast(depsgraph, start, d)
                if not (hit and obj.original.get(CLASS_KEY) == WATER):
                    break
                start = np.asarray(loc) + 1e-3 * np.asarray(d)
            if not hit or obj.original.get(CLASS_KEY) == WATER:
                continue
            z = float(np.dot(np.asarray(loc) - o, forward))
            if z < cfg.max_range_m:
                depth[r, c] = z
                seg[r, c] = int(obj.original.get(CLASS_KEY, SAND))
    return depth, seg


def render_blender(cfg: BlenderConfig) -> Path:
    """Render ``cfg.scenes × cfg.frames`` frames into a new dataset folder ``cfg.out``."""
    from tqdm import tqdm

    bpy = _bpy()
    out = Path(cfg.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UivnavError(f"{out} exists and is not empty; give a new --out")
    with atomic_folder(out) as tmp:
        make_folders(tmp)
        png = tmp / ".render.png"
        bar = tqdm(total=cfg.scenes * cfg.frames, desc="Blender frames", disable=not cfg.progress)
        fid = 0
        for i in range(cfg.scenes):
            spec = draw_scene(cfg.seed, i)
            scene, cam = build_scene(spec, cfg, seed=int(cfg.seed * 1000 + i))
            rows = []
            for j in range(cfg.frames):
                pose = draw_pose(spec, cfg.seed, i, j)
                rot = _pose_camera(cam, pose, cfg.tilt_down_deg)
                scene.render.filepath = str(png)
                bpy.ops.render.render(write_still=True)
                rgb = read_rgb(png, (cfg.width, cfg.height))
                depth, seg = cast_truth(scene, rot, pose[:3], cfg)
                write_frame(tmp, fid, rgb, depth, seg)
                rows.append(_row(fid, spec, i, cfg, j, pose, depth, seg))
                fid += 1
                bar.update()
            append_frames(tmp, rows)
        bar.close()
        png.unlink(missing_ok=True)
    return out


def _row(fid, spec: SceneSpec, index, cfg: BlenderConfig, frame, pose, depth, seg) -> dict:
    x, y, z, heading, pitch = pose
    return {
        "frame_id": fid,
        "world": spec.name,
        "site_index": -1,  # not a `uivnav dataset` site
        "ooi": "oyster",
        "site_seed": int(cfg.seed * 1000 + index),
        "seed": frame,
        "x_m": x,
        "y_m": y,
        "z_m": z,
        "heading_deg": math.degrees(heading),
        "pitch_deg": math.degrees(pitch),
        "altitude_m": z,  # the floor is flat at z = 0
        "water": f"blender_scatter{spec.scatter:.3f}_absorb"
        + "-".join(f"{v:.3f}" for v in spec.absorption_rgb),
        "width": cfg.width,
        "height": cfg.height,
        "max_range_m": cfg.max_range_m,
    }
