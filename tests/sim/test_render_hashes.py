"""The renderer's output is pinned: frames hashed before a refactor must hash the same after it.

``render_hashes.json`` holds SHA-256 digests of RGB, depth and seg for a few poses (noise-free
and noisy, three scenarios, two water types), taken before ``sim/render.py`` was split into
kernel, scene and jobs modules. numba compiles with ``fastmath`` for the host CPU, so the
digests hold on the CPU model they were taken on (recorded with them); elsewhere the test skips.
"""

import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from uivnav.sim.camera import CameraConfig
from uivnav.sim.render import Renderer
from uivnav.sim.scenarios import scenario
from uivnav.sim.vehicle import Pose

HASHES = Path(__file__).with_name("render_hashes.json")
CASES = (("e_shape", "coastal_3C"), ("rock_reef", "ocean_I"), ("pool", "coastal_3C"))


def _host_cpu() -> str:
    import llvmlite.binding

    return llvmlite.binding.get_host_cpu_name()


def frame_hashes() -> dict[str, str]:
    """Digests of ``rgb``/``depth``/``seg`` for each case, pose and noise setting."""
    out = {}
    for name, water in CASES:
        site = scenario(name)
        renderer = Renderer(site, CameraConfig(width=64, height=48), water, seed=3)
        rng = np.random.default_rng(7)
        for k in range(3):
            t = (k + 1) / 4
            x, y = site.width_m * t, site.height_m * (1 - t) + 1.0
            z = float(site.surface_height(x, y)) + 2.0 + 2.0 * k
            pose = Pose(x, y, z, 2.0 * math.pi * t, 0.1 * (k - 1))
            for noisy in (False, True):
                frame = renderer.render(pose, rng if noisy else None)
                for key in ("rgb", "depth", "seg"):
                    digest = hashlib.sha256(np.ascontiguousarray(getattr(frame, key))).hexdigest()
                    out[f"{name}/{k}/{'noisy' if noisy else 'clean'}/{key}"] = digest
    return out


def test_frames_are_bit_identical_to_the_saved_hashes():
    saved = json.loads(HASHES.read_text())
    if saved["cpu"] != _host_cpu():
        pytest.skip(f"hashes were taken on {saved['cpu']}, this CPU is {_host_cpu()}")
    assert frame_hashes() == saved["frames"]


if __name__ == "__main__":  # python tests/sim/test_render_hashes.py > tests/sim/render_hashes.json
    json.dump({"cpu": _host_cpu(), "frames": frame_hashes()}, sys.stdout, indent=1)
    print()
