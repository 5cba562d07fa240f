"""The batched VecEnv is exactly N copies of the gymnasium environment."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from sim import observation as obs_layout
from sim.landmark_env import LandmarkLocalization2DEnv
from sim.sensor_model import Reading, SensorModel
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


class _NeverDetects(SensorModel):
    """A sensor that never measures a landmark, counting the batches it is asked to sense."""

    name = "never"

    def __init__(self):
        self.calls = 0

    def sense(self, agent, landmarks, noise, draws, pose_error, slots):
        self.calls += 1
        none = np.zeros(landmarks.shape[:-1], dtype=bool)
        return Reading(none, landmarks + noise, None, none)


def test_a_sensor_model_given_to_the_batched_env_is_the_one_its_step_senses_with():
    never = _NeverDetects()
    venv = LandmarkVecEnv(3, n_landmarks=5, sensor_model=never, auto_reset=False)
    paper = LandmarkVecEnv(3, n_landmarks=5, auto_reset=False)
    venv.seed(2)
    paper.seed(2)
    np.testing.assert_array_equal(venv.reset(), paper.reset())
    # Start next to the landmarks, so the paper's sensor measures at once.
    options = [{"agent": [0.0, 0.0], "landmarks": np.zeros((5, 2))}] * 3
    venv.set_options(options)
    paper.set_options(options)
    prior = venv.reset().copy()
    paper.reset()
    sensed_never = sensed_paper = 0.0
    for _ in range(venv.task.horizon):
        actions = np.zeros((3, 2), dtype=np.float32)
        obs, _, _, infos = venv.step(actions)
        _, _, _, paper_infos = paper.step(actions)
        sensed_never += sum(i["sensed_reward"] + i["sensed_info_return"] for i in infos)
        sensed_paper += sum(i["sensed_reward"] for i in paper_infos)
    assert never.calls == venv.task.horizon
    assert sensed_never == 0.0
    assert sensed_paper > 0.0
    # No measurement moves an estimate: the means of the last observation are the prior's.
    np.testing.assert_array_equal(obs_layout.split(obs).mean, obs_layout.split(prior).mean)


def test_the_same_sensor_object_gives_the_same_steps_in_the_single_and_the_batched_env():
    never = _NeverDetects()
    batched = LandmarkVecEnv(2, n_landmarks=3, sensor_model=never)
    dummy = DummyVecEnv([lambda: LandmarkLocalization2DEnv(n_landmarks=3, sensor_model=never) for _ in range(2)])
    assert batched.sensor_model is never
    assert all(env.sensor_model is never for env in dummy.envs)
    batched.seed(4)
    dummy.seed(4)
    np.testing.assert_array_equal(batched.reset(), dummy.reset())
    rng = np.random.default_rng(1)
    for _ in range(2 * batched.task.horizon):
        actions = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        ob, rb, _, ib = batched.step(actions)
        od, rd, _, id_ = dummy.step(actions)
        np.testing.assert_array_equal(ob, od)
        np.testing.assert_array_equal(rb, rd)
        assert [i["sensed_return"] for i in ib] == [i["sensed_return"] for i in id_] == [0.0, 0.0]


def test_the_batched_env_takes_the_task_keywords_and_refuses_others():
    venv = LandmarkVecEnv(2, n_landmarks=3, action_scale=1.5, probit_shift=1.0)
    assert venv.task.action_scale == 1.5
    assert venv.task.sensor.probit_shift == 1.0
    with pytest.raises(TypeError, match=r"unknown keyword\(s\) \['radius'\].*'fov_size'"):
        LandmarkVecEnv(2, radius=2.0)
    with pytest.raises(TypeError, match="not both"):
        LandmarkVecEnv(2, task=venv.task, n_landmarks=3)


def test_a_batch_like_an_env_senses_with_that_env_s_sensor_model():
    env = LandmarkLocalization2DEnv(n_landmarks=3, motion_noise=0.1, sensor_model=_NeverDetects())
    venv = LandmarkVecEnv.like(gym.make("LandmarkLocalization2D-v0", n_landmarks=3), 2)
    assert venv.task == LandmarkLocalization2DEnv(n_landmarks=3).task
    venv = LandmarkVecEnv.like(env, 2, auto_reset=False)
    assert venv.sensor_model is env.sensor_model and venv.task is env.task and not venv.auto_reset

    class OwnSense(LandmarkLocalization2DEnv):
        def _sense(self):
            return super()._sense()

    with pytest.raises(ValueError, match="OwnSense senses through its own _sense"):
        LandmarkVecEnv.like(OwnSense(n_landmarks=3), 2)
