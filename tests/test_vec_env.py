"""The batched VecEnv is exactly N copies of the gymnasium environment."""

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from sim.landmark_env import LandmarkLocalization2DEnv
from sim.vec_env import LandmarkVecEnv


@pytest.mark.parametrize("kwargs", [{"n_landmarks": 3}, {"n_landmarks": 5, "motion_noise": 0.2, "fov_shape": "square"}])
def test_batched_equals_single_envs_over_several_episodes(kwargs):
    n_envs, seed = 4, 11
    batched = LandmarkVecEnv(n_envs, **kwargs)
    dummy = DummyVecEnv([lambda: LandmarkLocalization2DEnv(**kwargs) for _ in range(n_envs)])
    batched.seed(seed)
    dummy.seed(seed)
    np.testing.assert_array_equal(batched.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    horizon = batched.task.horizon
    sensed = 0.0
    for _ in range(3 * horizon + 2):  # crosses several auto-resets
        actions = rng.uniform(-1, 1, (n_envs, 2)).astype(np.float32)
        ob, rb, db, ib = batched.step(actions)
        od, rd, dd, id_ = dummy.step(actions)
        np.testing.assert_array_equal(ob, od)
        np.testing.assert_array_equal(rb, rd)
        np.testing.assert_array_equal(db, dd)
        for a, b in zip(ib, id_, strict=True):
            np.testing.assert_array_equal(a["sensed_gain"], b["sensed_gain"])
            assert a["sensed_gain"].shape == (batched.task.n_landmarks,)
            assert a["sensed_reward"] == b["sensed_reward"]
            assert a["sensed_return"] == b["sensed_return"]
            sensed += a["sensed_reward"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in b:
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
                assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
    assert sensed > 0  # some landmark was measured, so the sensed keys were exercised


def test_reset_options_per_env_and_no_auto_reset():
    venv = LandmarkVecEnv(2, n_landmarks=3, auto_reset=False)
    layouts = [[[1, 1], [2, 2], [3, 3]], [[-1, -1], [-2, -2], [-3, -3]]]
    venv.set_options([{"landmarks": layouts[0], "agent": [0, 0]}, {"landmarks": layouts[1], "agent": [1, 1]}])
    venv.seed(5)
    obs = venv.reset()
    np.testing.assert_array_equal(venv.landmarks, layouts)
    np.testing.assert_array_equal(obs[:, :2], [[0, 0], [1, 1]])
    for _ in range(venv.task.horizon):
        _, _, dones, _ = venv.step(np.zeros((2, 2)))
    assert dones.all()
    np.testing.assert_array_equal(venv.landmarks, layouts)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 2)))


def test_bad_actions_and_sizes():
    venv = LandmarkVecEnv(3)
    venv.reset()
    with pytest.raises(ValueError, match="not finite"):
        venv.step(np.array([[0, 0], [np.nan, 0], [0, 0]]))
    with pytest.raises(ValueError, match="num_envs"):
        LandmarkVecEnv(0)
