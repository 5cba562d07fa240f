"""LandmarkLocalizationMuJoCo-v0: API checks, determinism, sensing and resource use."""

import gc
import resource
import warnings

import gymnasium as gym
import numpy as np
import pytest

import sim
import sim.mujoco  # noqa: F401  (selects the OpenGL backend before mujoco is imported)
from perception.noise import DepthNoise
from sim.fov import in_fov
from sim.landmark_env import LandmarkLocalization2DEnv, make_task
from sim.mujoco.benchmark import benchmark_mujoco_env
from sim.mujoco.config import MuJoCoSensorConfig
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv


def rollout(env, seed, actions, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, info["measured"].copy(), info["estimates"].copy()))
        if terminated:
            break
    return out


def test_gymnasium_and_sb3_check_env_without_warnings():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(sim.ENV_ID_MUJOCO, render_mode="rgb_array")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)
        env.close()


def test_spaces_match_the_square_fov_2d_env():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3)
    flat = LandmarkLocalization2DEnv(n_landmarks=3, fov_shape="square", fov_size=2.0)
    assert env.observation_space == flat.observation_space
    assert env.action_space == flat.action_space
    assert env.task == flat.task
    env.close()
    with pytest.raises(ValueError, match="square"):
        LandmarkLocalizationMuJoCoEnv(task=make_task(3))


def test_seeded_determinism_with_depth_noise():
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 2))
    sensor = MuJoCoSensorConfig(depth_noise=DepthNoise(std=0.05))
    runs = []
    for _ in range(2):
        env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, sensor=sensor)
        runs.append(rollout(env, 7, actions))
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for a, b in zip(runs[0][1:], runs[1][1:], strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]


def test_same_episode_as_2d_and_measurements_near_truth():
    # Landmarks placed on the path: start above landmark 0, then fly over 1; 2 stays far away.
    options = {"landmarks": [[0.0, 0.0], [3.0, 0.0], [9.0, 9.0]], "agent": [0.0, 0.0]}
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, sensor=MuJoCoSensorConfig(depth_noise=DepthNoise()))
    flat = LandmarkLocalization2DEnv(n_landmarks=3, fov_shape="square", fov_size=2.0)
    obs, _ = env.reset(seed=1, options=options)
    obs2d, _ = flat.reset(seed=1, options=options)
    np.testing.assert_array_equal(obs, obs2d)  # same initial estimates: the 2-D part of the episode is shared
    _, _, _, _, info = env.step([0.0, 0.0])
    assert info["measured"].tolist() == [True, False, False]
    assert np.linalg.norm(info["measurements"][0] - [0.0, 0.0]) < 0.03
    _, _, _, _, info = env.step([1.0, 0.0])
    assert info["measured"].tolist() == [False, True, False]
    assert np.linalg.norm(info["measurements"][1] - [3.0, 0.0]) < 0.03
    for key in ("pixel_counts", "truncated", "occluded", "meas_var", "landmarks", "estimates", "mae"):
        assert key in info
    assert info["pixel_counts"][1] > 0 and info["meas_var"].shape == (3,)
    # With a calibrated variance far below σ² the estimate jumps to the measurement.
    assert np.abs(info["estimates"][1] - [3.0, 0.0]).max() < 0.05
    env.close()


def test_measured_set_matches_hard_fov_away_from_the_border():
    rng = np.random.default_rng(3)
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=5)
    agree = total = 0
    for episode in range(3):
        env.reset(seed=episode)
        for _ in range(env.task.horizon):
            _, _, terminated, _, info = env.step(rng.uniform(-1, 1, 2))
            q = np.abs(info["landmarks"] - env.agent).max(axis=1)
            clear = (q < 1.5) | (q > 2.5)  # well inside or well outside the footprint
            expected = in_fov(env.agent, info["landmarks"], env.task.sensor)
            agree += int((info["measured"][clear] == expected[clear]).sum())
            total += int(clear.sum())
    assert agree == total
    env.close()


def test_composite_render_and_substep_frames():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, render_mode="rgb_array", capture_substeps=True)
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    env.step([0.5, 0.5])
    frames = env.pop_substep_frames()
    assert len(frames) == env.scene_config.substeps - 1
    assert all(f.shape == frame.shape for f in frames)
    assert env.pop_substep_frames() == []
    env.close()


def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def test_creating_and_closing_envs_does_not_grow_memory():
    def cycle():
        env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3)
        env.reset(seed=0)
        env.step([0.1, 0.1])
        env.close()

    for _ in range(3):  # warm-up: driver and allocator caches
        cycle()
    gc.collect()
    before = rss_mb()
    for _ in range(15):
        cycle()
    gc.collect()
    grown = rss_mb() - before
    # A leaked context, scene or model costs megabytes a cycle; allow allocator noise only.
    assert grown < 10, f"RSS grew {grown:.1f} MB over 15 create/close cycles"


def test_benchmark_function():
    assert benchmark_mujoco_env(20) > 0
    with pytest.raises(ValueError):
        benchmark_mujoco_env(0)
