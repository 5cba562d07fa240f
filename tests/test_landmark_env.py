"""LandmarkLocalization2D-v0: API checks, determinism, reward terms, bad input."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sim
from sim.landmark_env import LandmarkLocalization2DEnv
from sim.sensor_model import PaperSensor, Reading


def rollout(env, seed, actions, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [obs]
    rewards = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards), info


@pytest.mark.parametrize("kwargs", [{}, {"n_landmarks": 3}, {"n_landmarks": 8, "fov_shape": "square"}])
def test_checkers_pass_without_warnings(kwargs):
    env = gym.make(sim.ENV_ID_2D, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)


def test_registration_and_spaces():
    assert gym.make(sim.ENV_ID_2D).spec.max_episode_steps == 15  # the default preset's horizon
    env = gym.make(sim.ENV_ID_2D, n_landmarks=8)
    assert env.spec.max_episode_steps == 18
    assert env.observation_space.shape == (2 + 4 * 8,)
    assert env.action_space.shape == (2,)
    assert env.unwrapped.task.horizon == 18 and env.unwrapped.task.bound == 12


def test_same_seed_same_episode_and_different_seed_differs():
    actions = np.random.default_rng(0).uniform(-1, 1, (15, 2))
    a = rollout(LandmarkLocalization2DEnv(), 42, actions)
    b = rollout(LandmarkLocalization2DEnv(), 42, actions)
    c = rollout(LandmarkLocalization2DEnv(), 43, actions)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_episode_terminates_at_horizon_and_reward_is_log_det_gain():
    env = LandmarkLocalization2DEnv(n_landmarks=3)
    obs, info0 = env.reset(seed=1)
    total = 0.0
    for k in range(8):
        obs, r, term, trunc, info = env.step(np.array([0.3, -0.2]))
        assert info["reward_terms"].keys() == {"landmark_0", "landmark_1", "landmark_2"}
        assert sum(info["reward_terms"].values()) == pytest.approx(r, rel=1e-12, abs=1e-12)
        total += r
        assert term == (k == 7) and not trunc
    expected = np.log(info["information"]).sum() - np.log(info0["information"]).sum()
    assert total == pytest.approx(expected, rel=1e-9)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_info_carries_truth_estimates_measurements_and_mae():
    env = LandmarkLocalization2DEnv(n_landmarks=3)
    landmarks = [[0.5, 0.0], [9.0, 9.0], [-9.0, 9.0]]
    env.reset(seed=0, options={"landmarks": landmarks, "agent": [0.0, 0.0]})
    _, _, _, _, info = env.step(np.zeros(2))
    np.testing.assert_array_equal(info["landmarks"], landmarks)
    assert info["measured"].tolist() == [True, False, False]
    assert set(info["measurements"]) == {0}
    assert info["mae"] == pytest.approx(np.abs(info["estimates"] - np.array(landmarks)).mean())


def test_reset_options_fix_episode():
    env = LandmarkLocalization2DEnv(n_landmarks=2)
    obs, info = env.reset(seed=3, options={"landmarks": [[1, 2], [3, 4]], "agent": [0.5, -0.5], "info": [25, 0.5]})
    np.testing.assert_array_equal(obs[:2], [0.5, -0.5])
    np.testing.assert_array_equal(info["information"], [[25, 25], [0.5, 0.5]])
    np.testing.assert_array_equal(info["landmarks"], [[1, 2], [3, 4]])


def test_initial_information_per_landmark_kwarg():
    env = LandmarkLocalization2DEnv(n_landmarks=3, init_info=[25, 0.5, 0.5])
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["information"][:, 0], [25, 0.5, 0.5])
    assert env.observation_space.high[2] >= 25


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_landmarks": 0}, "n_landmarks"),
        ({"n_landmarks": -2}, "n_landmarks"),
        ({"bound": 0.0}, "bound"),
        ({"bound": -1.0}, "bound"),
        ({"horizon": 0}, "horizon"),
        ({"fov_shape": "hexagon"}, "fov_shape"),
        ({"sigma": float("nan")}, "sigma"),
        ({"init_info": [1.0, 2.0]}, "init_info"),
        ({"motion_noise": -0.1}, "motion_noise must be a finite number >= 0"),
        ({"motion_noise": float("inf")}, "motion_noise must be a finite number >= 0"),
    ],
)
def test_bad_construction_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LandmarkLocalization2DEnv(**kwargs)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"landmarks": [[0, 0], [1, 1]]}, "5x2"),
        ({"landmarks": [0, 0, 1, 1, 2]}, "5x2"),
        ({"landmarks": [[0, 0, 0]] * 5}, "5x2"),
        ({"landmarks": [[0, np.nan]] * 5}, "finite"),
        ({"agent": [1, 2, 3]}, "agent"),
        ({"info": [1, 2]}, "information"),
        ({"info": -1}, "information"),
        ({"speed": 3}, "unknown"),
    ],
)
def test_bad_reset_options(options, match):
    env = LandmarkLocalization2DEnv()
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("action", [[np.nan, 0.0], [0.0, np.inf], [1.0, 2.0, 3.0]])
def test_bad_actions(action):
    env = LandmarkLocalization2DEnv()
    env.reset(seed=0)
    state = env.agent.copy()
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    np.testing.assert_array_equal(env.agent, state)


def test_render_rgb_array():
    env = LandmarkLocalization2DEnv(render_mode="rgb_array", fov_shape="square")
    env.reset(seed=0)
    env.step(np.array([1.0, 0.0]))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 5  # something was drawn


def test_initial_information_randomization_for_training():
    always = LandmarkLocalization2DEnv(n_landmarks=4, task=None, init_info=0.5)
    plain = always.reset(seed=5)[0]
    from sim.landmark_env import make_task

    env = LandmarkLocalization2DEnv(task=make_task(4, high_info_prob=1.0, high_info=25.0))
    obs, info = env.reset(seed=5)
    assert sorted(info["information"][:, 0].tolist()) == [0.5, 0.5, 0.5, 25.0]
    assert env.observation_space.contains(obs)
    # The draw comes last: layouts, start and estimates are those of the plain task.
    np.testing.assert_array_equal(obs[:2], plain[:2])
    np.testing.assert_array_equal(obs[-8:], plain[-8:])
    fixed = env.reset(seed=5, options={"info": 0.5})[1]["information"]
    assert np.all(fixed == 0.5)
    with pytest.raises(ValueError, match="high_info_prob"):
        make_task(4, high_info_prob=1.5)


def run_to_end(env, seed=0):
    env.reset(seed=seed)
    steps = 0
    while True:
        _, _, term, trunc, _ = env.step(np.zeros(2))
        steps += 1
        if term or trunc:
            return steps, term


@pytest.mark.parametrize("horizon", [3, 250])
def test_registered_time_limit_follows_the_horizon(horizon):
    env = gym.make(sim.ENV_ID_2D, n_landmarks=3, horizon=horizon)
    assert env.spec.max_episode_steps == horizon
    assert run_to_end(env) == (horizon, True)


def test_sensed_information_in_step_info():
    env = LandmarkLocalization2DEnv(n_landmarks=3)
    landmarks = [[0.5, 0.0], [2.6, 0.0], [-9.0, 9.0]]  # measured, soft margin only, far away
    _, info0 = env.reset(seed=0, options={"landmarks": landmarks, "agent": [0.0, 0.0]})
    np.testing.assert_array_equal(info0["sensed_information"], info0["information"])
    assert info0["sensed_return"] == 0.0
    total, reward_terms = 0.0, np.zeros(3)
    for _ in range(env.task.horizon):
        _, _, term, _, info = env.step(np.zeros(2))
        gain = info["sensed_gain"]
        assert isinstance(gain, np.ndarray) and gain.shape == (3,)
        assert np.all(gain[~info["measured"]] == 0) and np.all(gain[info["measured"]] > 0)
        assert info["sensed_reward"] == pytest.approx(gain.sum(), abs=1e-12)
        total += info["sensed_reward"]
        assert info["sensed_return"] == pytest.approx(total, rel=1e-12)
        reward_terms += [info["reward_terms"][f"landmark_{j}"] for j in range(3)]
    assert term
    # Every step measured landmark 0 alone: Yₛ = Y₀ + T · I / σ² there, Y₀ elsewhere.
    t, m = env.task.horizon, 1 / env.task.sensor.sigma**2
    np.testing.assert_allclose(info["sensed_information"], [[0.5 + t * m] * 2, [0.5] * 2, [0.5] * 2])
    assert info["sensed_return"] == pytest.approx(2 * np.log((0.5 + t * m) / 0.5), rel=1e-12)
    assert reward_terms[1] > 1.0  # the paper's reward gains from the soft margin; the sensed does not


class VarianceSensor(PaperSensor):
    """A sensor model that reports a variance per measurement (as the MuJoCo chain and the twins do)."""

    def sense(self, agent, landmarks, noise, draws, pose_error, slots):
        r = super().sense(agent, landmarks, noise, draws, pose_error, slots)
        return Reading(r.measured, r.z, np.where(r.measured, 0.1 * (1 + np.arange(len(r.measured))), np.inf), r.in_fov)


def test_sensed_information_keeps_the_papers_unit_and_measured_information_adds_one_over_v():
    env = LandmarkLocalization2DEnv(n_landmarks=2)
    env = LandmarkLocalization2DEnv(n_landmarks=2, sensor_model=VarianceSensor(env.task.sensor))
    env.reset(seed=0, options={"landmarks": [[0.5, 0.0], [0.0, -1.0]], "agent": [0.0, 0.0]})
    steps, honest = 3, np.zeros(2)
    for _ in range(steps):
        _, _, _, _, info = env.step(np.zeros(2))
        honest += info["sensed_info_gain"]
    assert info["measured"].tolist() == [True, True]
    m = env.task.sensor.measurement_info
    np.testing.assert_allclose(info["sensed_information"], [[0.5 + steps * m] * 2] * 2)
    # Brute force: Y₀ plus the sum of 1/V over the detections, per landmark.
    expected = 0.5 + steps / np.array([0.1, 0.2])
    np.testing.assert_allclose(info["measured_information"], np.repeat(expected[:, None], 2, axis=1))
    assert info["sensed_info_return"] == pytest.approx(2 * np.log(expected / 0.5).sum(), rel=1e-12)
    assert honest.sum() == pytest.approx(info["sensed_info_return"], rel=1e-12)
    # The paper's information keeps M = I / σ²; the variance only reaches the Kalman gain.
    assert np.all(info["information"] < 0.5 + steps * m + 1e-9)


def test_settings_are_forwarded_by_keyword_only():
    from sim.landmark_env import make_task

    with pytest.raises(TypeError):
        make_task(3, 8)  # a positional horizon could silently land in the wrong field
    with pytest.raises(TypeError):
        LandmarkLocalization2DEnv(3, 8)
    assert make_task(n_landmarks=3, horizon=9, bound=7.0).horizon == 9


def test_every_config_field_is_an_env_keyword_and_no_other():
    from dataclasses import fields

    from sim.config import SensorConfig, TaskConfig
    from sim.landmark_task import TASK_KEYWORDS

    # A value other than the default for every field, by keyword: each must land in its field.
    settings = dict(n_landmarks=4, horizon=7, bound=6.0, agent_start_bound=1.5, action_scale=2.0, motion_noise=0.1,
                    init_info=0.7, high_info_prob=0.2, high_info=9.0, sensed_info_weight=0.5, sigma=0.4, kappa=0.3,
                    probit_shift=1.5,
                    fov_shape="square", fov_size=2.5)  # fmt: skip
    assert sorted(settings) == sorted(TASK_KEYWORDS)
    task = gym.make(sim.ENV_ID_2D, **settings).unwrapped.task
    for f in fields(TaskConfig):
        if f.name != "sensor":
            assert getattr(task, f.name) == settings[f.name], f.name
    for f in fields(SensorConfig):
        assert getattr(task.sensor, f.name) == settings[f.name], f.name
    with pytest.raises(TypeError, match=r"unknown keyword\(s\) \['n', 'radius'\]; valid keywords: \['n_landmarks'"):
        gym.make(sim.ENV_ID_2D, n=3, radius=2.0)
    with pytest.raises(TypeError, match="not both"):
        LandmarkLocalization2DEnv(task=task, sigma=0.3)


def test_numpy_scalars_and_arrays_are_accepted_like_python_numbers():
    env = LandmarkLocalization2DEnv(
        n_landmarks=np.int64(5), horizon=np.int32(7), sigma=np.float32(0.5), init_info=np.ones(5)
    )
    assert env.task.n_landmarks == 5 and type(env.task.n_landmarks) is int
    assert env.task.horizon == 7 and env.task.init_info == (1.0,) * 5
    assert type(env.task.sensor.sigma) is float
    obs, info = env.reset(seed=0)
    assert obs.shape == (22,) and np.all(info["information"] == 1.0)
    gym_env = gym.make(sim.ENV_ID_2D, n_landmarks=np.int64(3), init_info=np.float64(0.7))
    assert gym_env.spec.max_episode_steps == 8 and gym_env.unwrapped.task.init_info == 0.7


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_landmarks": "5"}, r"n_landmarks must be a positive integer .*'5' \(str\)"),
        ({"n_landmarks": True}, r"n_landmarks must be a positive integer .*True \(bool\)"),
        ({"n_landmarks": 5.0}, "n_landmarks must be a positive integer"),
        ({"horizon": np.bool_(True)}, "horizon must be a positive integer"),
        ({"sigma": "0.5"}, r"sigma must be a finite number > 0, got '0.5' \(str\)"),
        ({"kappa": True}, "kappa must be a finite number > 0"),
        ({"init_info": ["0.5"] * 5}, "init_info must be a finite number > 0"),
        ({"init_info": "0.5"}, "init_info must be a finite number > 0"),
        ({"init_info": np.ones((5, 2))}, "init_info must be a number or one number per landmark"),
        ({"high_info_prob": np.float32(1.5)}, r"high_info_prob must be a number in \[0, 1\]"),
        ({"fov_shape": 3}, "fov_shape must be one of"),
    ],
)
def test_strings_bools_and_wrong_kinds_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LandmarkLocalization2DEnv(**kwargs)


def test_shared_validators_accept_numpy_scalars():
    from sim.config import check_fraction, check_non_negative_int, check_positive, check_positive_int

    assert check_positive_int("n", np.int64(5)) == 5
    assert check_non_negative_int("n", np.uint8(0)) == 0
    assert check_positive("x", np.float32(0.5)) == 0.5
    assert check_fraction("p", np.float64(1.0)) == 1.0
    for bad in ("5", b"5", True, np.bool_(False), None, [5]):
        with pytest.raises(ValueError, match="^n must be a positive integer"):
            check_positive_int("n", bad)
        with pytest.raises(ValueError, match="^x must be a finite number > 0"):
            check_positive("x", bad)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"landmarks": [["1", "2"]] * 5}, "numbers only"),
        ({"landmarks": [[1, 2], [3, 4], [5, 6], [7, 8], ["9", 10]]}, "numbers only"),
        ({"landmarks": [[True, False]] * 5}, "numbers only"),
        ({"agent": ["0", "0"]}, "numbers only"),
        ({"info": "0.5"}, "numbers only"),
        ({"agent": [1e6, 0.0]}, r"options\['agent'\] must lie in \[-12, 12\] m"),
        ({"landmarks": [[0, 0]] * 4 + [[0, -1e4]]}, r"options\['landmarks'\] must lie in \[-52, 52\] m"),
    ],
)
def test_reset_options_refuse_strings_and_positions_outside_the_observation_bounds(options, match):
    env = LandmarkLocalization2DEnv()
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_reset_positions_at_the_limits_keep_observations_in_the_space():
    env = LandmarkLocalization2DEnv(n_landmarks=2, motion_noise=0.2)
    agent_limit, landmark_limit = env.task.reset_limits()
    obs, _ = env.reset(seed=0, options={"agent": [agent_limit] * 2, "landmarks": [[landmark_limit] * 2] * 2})
    assert env.observation_space.contains(obs)
    for _ in range(env.task.horizon):
        obs, *_ = env.step(np.ones(2))
        assert env.observation_space.contains(obs)
