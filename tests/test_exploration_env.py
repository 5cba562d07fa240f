import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sim
from sim.exploration_env import (
    ALPHA_MAP,
    AnalyticExplorationSensor,
    ExplorationConfig,
    ExplorationReading,
    ExplorationVecEnv,
    JointExploration2DEnv,
    calibrate_normalizers,
    make_config,
    observation_space,
)
from sim.information import filter_update


def test_registered_and_checkers_pass_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make(sim.ENV_ID_EXPLORATION).unwrapped)
        gym_check_env(gym.make(sim.ENV_ID_EXPLORATION, render_mode="rgb_array").unwrapped)
        sb3_check_env(JointExploration2DEnv())


def test_spaces_and_defaults():
    env = JointExploration2DEnv()
    assert set(env.observation_space.spaces) == {"landmarks", "map"}
    assert env.observation_space["landmarks"].shape == (22,)
    assert env.observation_space["map"].shape == (2 * 30 * 30,)
    obs, _ = env.reset(seed=3)
    assert np.all((obs["landmarks"][:2] >= 13) & (obs["landmarks"][:2] <= 17))
    assert np.all((env.episode.landmarks >= 5) & (env.episode.landmarks <= 25))
    assert env.config.horizon == 15 and env.config.n_landmarks == 5


@pytest.mark.parametrize("rho", [-0.1, 1.5, float("nan")])
def test_rho_validated(rho):
    with pytest.raises(ValueError, match="rho"):
        JointExploration2DEnv(rho=rho)


def test_bad_tile_and_obstacles_raise():
    with pytest.raises(ValueError, match="tile size"):
        JointExploration2DEnv(tile=0.0)
    env = JointExploration2DEnv()
    with pytest.raises(ValueError, match="outside the area"):
        env.reset(seed=0, options={"obstacles": [[28.0, 28.0, 31.0, 29.0]]})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(seed=0, options={"walls": []})


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, info["reward_terms"]))
    return out


def test_same_seed_same_episode():
    actions = np.random.default_rng(0).uniform(-1, 1, size=(15, 2))
    a, b = _rollout(JointExploration2DEnv(), 5, actions), _rollout(JointExploration2DEnv(), 5, actions)
    for x, y in zip(a[1:], b[1:], strict=True):
        np.testing.assert_array_equal(x[0]["map"], y[0]["map"])
        np.testing.assert_array_equal(x[0]["landmarks"], y[0]["landmarks"])
        assert x[1] == y[1]
    assert a[-1][2] is True


@pytest.mark.parametrize("rho", [0.0, 0.2, 1.0])
def test_reward_terms_sum_to_reward_and_reuse_the_landmark_filter(rho):
    env = JointExploration2DEnv(rho=rho)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for t in range(15):
        before = env.state
        ep = env.episode
        _, reward, _, _, info = env.step(rng.uniform(-1, 1, 2))
        terms = info["reward_terms"]
        assert set(terms) == {"land", "map"}
        assert terms["land"] + terms["map"] == reward
        assert terms["land"] == pytest.approx(rho * env.config.alpha_land * info["r_land"])
        assert terms["map"] == pytest.approx((1 - rho) * env.config.alpha_map * info["r_map"])
        measured = info["measured"]
        belief = filter_update(
            env.state.agent, before.mean, before.info, ep.landmarks + ep.meas_noise[t], measured, env.config.sensor
        )
        assert info["r_land"] == pytest.approx(belief.gains.sum())
        np.testing.assert_allclose(env.state.mean, belief.mean)
        assert 0.0 <= info["coverage"] <= 1.0 and 0.0 <= info["map_error"] <= 1.0


def test_fixing_the_layout_keeps_the_noise():
    env = JointExploration2DEnv()
    env.reset(seed=4)
    free = env.episode
    env.reset(seed=4, options={"obstacles": [[0.0, 0.0, 3.0, 3.0]], "agent": [15.0, 15.0]})
    fixed = env.episode
    np.testing.assert_array_equal(free.map_noise, fixed.map_noise)
    np.testing.assert_array_equal(free.landmarks, fixed.landmarks)
    assert fixed.occupancy.reshape(30, 30)[:3, :3].min() == 1.0 and fixed.occupancy.sum() == 9 - 891


def test_vec_env_matches_gymnasium_envs():
    n, seed = 3, 7
    venv = ExplorationVecEnv(n)
    venv.seed(seed)
    envs = [JointExploration2DEnv() for _ in range(n)]
    obs_v = venv.reset()
    obs_s = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    rng = np.random.default_rng(0)
    for _ in range(2 * 15):  # two episodes: across the auto-reset
        actions = rng.uniform(-1, 1, size=(n, 2))
        obs_v, rew_v, done_v, infos = venv.step(actions)
        for i, e in enumerate(envs):
            o, r, term, _, info = e.step(actions[i])
            assert done_v[i] == term
            assert rew_v[i] == pytest.approx(r, rel=1e-6, abs=1e-6)
            if term:
                for key in ("landmarks", "map"):
                    np.testing.assert_allclose(infos[i]["terminal_observation"][key], o[key], rtol=1e-6)
                assert infos[i]["coverage"] == pytest.approx(info["coverage"])
                assert infos[i]["mae"] == pytest.approx(info["mae"])
                o, _ = e.reset()
            obs_s[i] = o
        for key in ("landmarks", "map"):
            np.testing.assert_allclose(obs_v[key], np.stack([o[key] for o in obs_s]), rtol=1e-6, atol=1e-6)


class HalfTiles(AnalyticExplorationSensor):
    """The analytic sensor that never reads the left half of the map, and reports V = 4σ²."""

    def read(self, agent, landmarks, occupancy, meas_noise, map_noise, centres):
        r = super().read(agent, landmarks, occupancy, meas_noise, map_noise, centres)
        right = centres[:, 0] >= 15.0
        return ExplorationReading(
            r.landmark_z,
            r.landmark_measured,
            r.tile_z,
            r.tiles_read & right,
            np.full((*r.landmark_measured.shape, 1), 4.0),
        )


def test_a_sensor_given_to_the_env_is_the_one_the_batched_env_reads_with():
    env = JointExploration2DEnv(sensor_model=HalfTiles(ExplorationConfig().sensor))
    venv = ExplorationVecEnv.from_env(env, 2)
    assert venv.sensor_model is env.sensor_model
    venv.seed(5)
    venv.reset()
    plain = JointExploration2DEnv()
    env.reset(seed=5)
    plain.reset(seed=5)
    rng = np.random.default_rng(1)
    rewards, plain_rewards = [], []
    for _ in range(6):
        action = rng.uniform(-1, 1, 2)
        rewards.append(env.step(action)[1])
        plain_rewards.append(plain.step(action)[1])
    # The left half is never read: its tiles keep their prior, the plain sensor's do not. The
    # reward is the soft-FoV information, which does not depend on what was read.
    left = env.centres[:, 0] < 15.0
    assert env.state.count[left].sum() == 0 and plain.state.count[left].sum() > 0
    assert not np.allclose(env.state.map_mean, plain.state.map_mean)
    np.testing.assert_allclose(rewards, plain_rewards)
    # The batch reads with the same object: its first env equals a single env of the same seed.
    single = JointExploration2DEnv(sensor_model=env.sensor_model)
    single.reset(seed=5)
    for _ in range(4):
        action = rng.uniform(-1, 1, 2)
        reward_v = venv.step(np.stack([action, action]))[1]
        assert reward_v[0] == pytest.approx(single.step(action)[1], rel=1e-6, abs=1e-6)


def test_a_bad_sensor_and_a_rendered_env_are_refused():
    with pytest.raises(TypeError, match="read"):
        JointExploration2DEnv(sensor_model=object())

    class Rendered(JointExploration2DEnv):
        def _read(self, true):
            return super()._read(true)

    with pytest.raises(ValueError, match="senses through its own _read"):
        ExplorationVecEnv.from_env(Rendered(), 2)


def test_normalizer_matches_its_calibration():
    cal = calibrate_normalizers(ExplorationConfig(), episodes=400, seed=1)
    assert cal["alpha_map"] == pytest.approx(ALPHA_MAP, rel=0.15)


def test_clustered_landmarks_lie_in_one_square_and_keep_the_paper_stream():
    from sim.exploration_env import sample_episode

    paper = ExplorationConfig()
    always = ExplorationConfig(cluster_prob=1.0, cluster_size=5.0)
    half = ExplorationConfig(cluster_prob=0.5)
    lo, hi = paper.landmark_area
    spans, clustered = [], 0
    for seed in range(200):
        a = sample_episode(np.random.default_rng(seed), paper)
        b = sample_episode(np.random.default_rng(seed), always)
        # The clustered draw only appends draws: everything but the landmarks is the paper's episode.
        np.testing.assert_array_equal(a.agent, b.agent)
        np.testing.assert_array_equal(a.obstacles, b.obstacles)
        np.testing.assert_array_equal(a.map_noise, b.map_noise)
        np.testing.assert_allclose(b.mean - b.landmarks, a.mean - a.landmarks, atol=1e-12)
        assert np.all(b.landmarks >= lo) and np.all(b.landmarks <= hi)
        spans.append(np.ptp(b.landmarks, axis=0).max())
        h = sample_episode(np.random.default_rng(seed), half)
        clustered += bool(np.ptp(h.landmarks, axis=0).max() <= 5.0) and not np.array_equal(h.landmarks, a.landmarks)
    assert max(spans) <= 5.0
    assert 0.35 < clustered / 200 < 0.65
    # The paper's stream is unchanged by the option's existence (cluster_prob = 0 draws nothing more).
    rng = np.random.default_rng(3)
    sample_episode(rng, paper)
    assert rng.random() == _after_one_episode(3)


def _after_one_episode(seed):
    rng = np.random.default_rng(seed)
    cfg = ExplorationConfig()
    rng.uniform(*cfg.landmark_area, size=(cfg.n_landmarks, 2))
    rng.uniform(*cfg.agent_area, size=2)
    from sim.exploration import sample_obstacles

    sample_obstacles(rng, cfg.map)
    rng.standard_normal((cfg.n_landmarks, 2))
    rng.standard_normal((cfg.horizon, cfg.n_landmarks, 2))
    rng.standard_normal((cfg.horizon, cfg.map.n_tiles))
    return rng.random()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cluster_prob": 1.5}, "cluster_prob"),
        ({"cluster_size": 0.0}, "cluster_size"),
        ({"cluster_size": 25.0}, "width"),
    ],
)
def test_bad_cluster_settings_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        JointExploration2DEnv(**kwargs)


def test_time_input_carries_the_share_of_the_episode_left():
    config = make_config(time_input=True)
    space = observation_space(config)
    assert set(space.spaces) == {"landmarks", "map", "time"} and space["time"].shape == (1,)
    assert set(observation_space(ExplorationConfig()).spaces) == {"landmarks", "map"}  # the paper's, by default
    env = JointExploration2DEnv(config=config)
    obs, _ = env.reset(seed=3)
    seen = [float(obs["time"][0])]
    for _ in range(config.horizon):
        obs, *_ = env.step(np.zeros(2))
        seen.append(float(obs["time"][0]))
        assert space.contains(obs)
    np.testing.assert_allclose(seen, 1 - np.arange(config.horizon + 1) / config.horizon, atol=1e-7)
    venv = ExplorationVecEnv(2, config=config)
    venv.seed(3)
    batch = venv.reset()
    assert batch["time"].shape == (2, 1) and np.all(batch["time"] == 1.0)
    batch, *_ = venv.step(np.zeros((2, 2)))
    np.testing.assert_allclose(batch["time"], 1 - 1 / config.horizon)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make(sim.ENV_ID_EXPLORATION, time_input=True).unwrapped)
        sb3_check_env(JointExploration2DEnv(config=config))


def test_env_keywords_are_the_config_fields_keyword_only():
    from sim.exploration_task import EXPLORATION_KEYWORDS

    config = gym.make(sim.ENV_ID_EXPLORATION, sigma=0.3, map_sigma=0.8, prior_info=2.0, tile=2.0, rho=1.0,
                      agent_area=(12.0, 18.0)).unwrapped.config  # fmt: skip
    assert (config.sensor.sigma, config.map.sigma, config.map.prior_info, config.map.tile) == (0.3, 0.8, 2.0, 2.0)
    assert (config.rho, config.agent_area) == (1.0, (12.0, 18.0))
    assert {"map_sigma", "sigma", "tile", "time_input", "cluster_prob"} <= set(EXPLORATION_KEYWORDS)
    assert "map" not in EXPLORATION_KEYWORDS and "sensor" not in EXPLORATION_KEYWORDS
    with pytest.raises(TypeError, match=r"unknown keyword\(s\) \['tiles'\]; valid keywords: \['rho'"):
        JointExploration2DEnv(tiles=2.0)
    with pytest.raises(TypeError, match=r"unknown keyword\(s\) \['size_of_map'\]"):
        ExplorationVecEnv(2, size_of_map=20.0)
    with pytest.raises(TypeError):
        make_config(0.5)  # a positional rho could land in the wrong field
    with pytest.raises(TypeError):
        JointExploration2DEnv(0.5)
    with pytest.raises(TypeError, match="not both"):
        JointExploration2DEnv(config=config, rho=0.2)
