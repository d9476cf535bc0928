import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from uivnav.errors import UivnavError
from uivnav.sim.camera import CameraConfig
from uivnav.sim.env import SurveyEnv
from uivnav.sim.world import OBSTACLE, SiteMap, StartPose

TINY = CameraConfig(width=32, height=24)


def _env(site, **kw) -> SurveyEnv:
    return SurveyEnv(site=site, camera=TINY, **kw)


def test_passes_the_gymnasium_env_checker(half_ooi_site):
    env = gym.make(
        "uivnav/Survey-v0",
        site=half_ooi_site,
        camera=TINY,
        random_start=True,
        water="random",
        render_mode="rgb_array",
    )
    check_env(env.unwrapped, skip_render_check=False)


def test_registered_id_builds_the_env(half_ooi_site):
    env = gym.make("uivnav/Survey-v0", site=half_ooi_site, camera=TINY)
    obs, info = env.reset(seed=0)
    assert obs["rgb"].shape == (24, 32, 3) and obs["depth"].dtype == np.float32
    assert set(info) >= {"pose", "collided", "out_of_site", "distance_m", "metrics"}
    assert set(info["metrics"]) >= {
        "path_length_m",
        "ooi_distance_m",
        "ooi_imaged_share",
        "collisions",
    }


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    frames, poses = [obs["rgb"]], [info["pose"]]
    for a in actions:
        obs, _, term, trunc, info = env.step(a)
        frames.append(obs["rgb"])
        poses.append(info["pose"])
        if term or trunc:
            break
    return np.stack(frames), np.stack(poses)


def test_same_seed_same_frames_and_trajectory(half_ooi_site):
    actions = np.random.default_rng(0).integers(0, 7, size=(6, 2))
    a = _rollout(_env(half_ooi_site, random_start=True), 11, actions)
    b = _rollout(_env(half_ooi_site, random_start=True), 11, actions)
    c = _rollout(_env(half_ooi_site, random_start=True), 12, actions)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1][0], c[1][0])  # another seed, another random start


def test_distance_budget_truncates(half_ooi_site):
    env = _env(half_ooi_site, budget_m=3.0)
    env.reset(seed=0)
    flags = [env.step(np.array([3, 3]))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_collision_terminates_with_a_penalty():
    classes = np.zeros((20, 40), np.uint8)
    classes[:, 10:] = OBSTACLE  # wall at x = 5 m
    site = SiteMap("wall", classes, 0.5, start=StartPose(3.5, 5.0, 0.0, 3.0))
    env = _env(site, crash_penalty=10.0)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.array([3, 3]))
    _, reward, terminated, truncated, info = env.step(np.array([3, 3]))
    assert terminated and not truncated and info["collided"]
    assert reward <= -10.0
    assert info["metrics"]["collisions"] == 1


def test_flying_over_ooi_is_rewarded(half_ooi_site):
    site = half_ooi_site.with_start(StartPose(2.0, 7.5, 0.0, 5.0))  # northern half is OOI
    env = _env(site)
    env.reset(seed=0)
    _, reward, *_ = env.step(np.array([3, 3]))
    assert reward == pytest.approx(1.0)


def test_bad_arguments_are_user_errors(half_ooi_site):
    with pytest.raises(UivnavError, match="budget_m"):
        _env(half_ooi_site, budget_m=0)
    with pytest.raises(UivnavError, match="not both"):
        SurveyEnv(scenario="grid_world", site=half_ooi_site)
    env = _env(half_ooi_site)
    env.reset(seed=0)
    with pytest.raises(UivnavError, match="outside 0..6"):
        env.step(np.array([9, 3]))
