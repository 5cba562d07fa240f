"""Beyond the paper: one attention model over a mix of landmark counts (padding + mask)."""

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from policies.networks import policy_class, policy_kwargs
from sim import observation as layout
from sim.config import SensorConfig, TaskConfig, preset_horizon_bound
from sim.information import filter_update
from sim.vec_env import LandmarkVecEnv


def test_masked_filter_update_equals_update_of_the_real_slots():
    sensor = SensorConfig()
    rng = np.random.default_rng(0)
    agent = rng.uniform(-2, 2, 2)
    mean = rng.uniform(-3, 3, (3, 2))
    info = rng.uniform(0.5, 5, (3, 2))
    z = mean + rng.normal(0, 0.5, (3, 2))
    measured = np.array([True, False, True])
    real = filter_update(agent, mean, info, z, measured, sensor)
    pad_mean = np.concatenate([mean, np.zeros((2, 2))])
    pad_info = np.concatenate([info, np.zeros((2, 2))])
    pad_z = np.concatenate([z, np.zeros((2, 2))])
    mask = np.array([True, True, True, False, False])
    padded = filter_update(agent, pad_mean, pad_info, pad_z, np.ones(5, bool), sensor, mask=mask)
    measured_padded = filter_update(agent, pad_mean, pad_info, pad_z, np.r_[measured, True, True], sensor, mask=mask)
    np.testing.assert_allclose(measured_padded.mean[:3], real.mean)
    np.testing.assert_allclose(measured_padded.info[:3], real.info)
    np.testing.assert_allclose(measured_padded.gains[:3], real.gains)
    for out in (padded, measured_padded):
        assert np.all(out.info[3:] == 0) and np.all(out.gains[3:] == 0) and np.all(out.mean[3:] == 0)


def test_mixed_env_draws_counts_with_their_presets():
    venv = LandmarkVecEnv(32, landmark_counts=(3, 5, 8))
    venv.seed(1)
    obs = venv.reset()
    assert obs.shape == (32, layout.observation_size(8))
    counts = venv.mask.sum(axis=1)
    assert set(counts) == {3, 5, 8}
    for i, n in enumerate(counts):
        assert venv.horizon[i] == preset_horizon_bound(int(n))[0]
        assert np.all(venv.information[i, n:] == 0) and np.all(venv.information[i, :n] == 0.5)
    for _ in range(40):
        counts = venv.mask.sum(axis=1)
        obs, rewards, dones, infos = venv.step(np.random.default_rng(0).uniform(-1, 1, (32, 2)))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
        # The sensed information covers each episode's real landmarks only.
        assert [len(info["sensed_gain"]) for info in infos] == counts.tolist()
        assert all(0 < infos[i]["mae"] < 5 for i in np.flatnonzero(dones))
    with pytest.raises(ValueError, match="fixed landmark count"):
        venv.set_options({"agent": [0, 0]})
        venv.reset()


def test_attention_ignores_padding_slots():
    env = LandmarkVecEnv(4, landmark_counts=(3, 8))
    model = PPO(
        policy_class("ppo-att"),
        env,
        seed=0,
        device="cpu",
        policy_kwargs=policy_kwargs("ppo-att"),
        n_steps=16,
        batch_size=32,
    )
    small = LandmarkVecEnv(5, n_landmarks=3)
    small.seed(2)
    obs = small.reset()
    obs, *_ = small.step(np.full((5, 2), 0.4))
    padded = layout.pad(obs, 8)
    assert padded.shape == (5, layout.observation_size(8))
    assert layout.padding_mask(layout.split(padded).info).sum(axis=1).tolist() == [3] * 5
    # Padding slots that looked like real landmarks (information > 0) would change the output.
    agent, info, mean = layout.split(padded)
    unmasked = layout.build(agent, np.where(info == 0, 0.5, info), np.where(info == 0, agent[:, None], mean))
    with torch.no_grad():
        a = model.policy._predict(torch.as_tensor(obs), deterministic=True)
        b = model.policy._predict(torch.as_tensor(padded), deterministic=True)
        c = model.policy._predict(torch.as_tensor(unmasked), deterministic=True)
        v1 = model.policy.predict_values(torch.as_tensor(obs))
        v2 = model.policy.predict_values(torch.as_tensor(padded))
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(v1, v2)
    assert (a - c).abs().max() > 1e-4


def test_short_mixed_training_and_validation(tmp_path):
    from policies.run import TrainRun
    from policies.settings import PPOSettings
    from policies.tasks.landmark import LandmarkOptions
    from policies.training import train

    settings = PPOSettings(
        n_envs=8, n_steps=32, batch_size=256, n_epochs=1, eval_every=512, eval_episodes=4, checkpoint_every=512
    )
    run = TrainRun(
        tmp_path / "mixed", LandmarkOptions("ppo-att", TaskConfig.preset(8), landmark_counts=(3, 8)), 0, 1024, settings
    )
    manifest = train(run, resume=False, progress_bar=False, log_tensorboard=False)
    assert manifest["landmark_counts"] == [3, 8]
    assert set(manifest["final_validation"]["per_count"]) == {"3", "8"}


def test_every_task_option_reaches_every_count():
    task = TaskConfig.preset(8, high_info_prob=0.5, high_info=30.0, motion_noise=0.2, init_info=0.7)
    venv = LandmarkVecEnv(4, task=task, landmark_counts=(3, 5, 8))
    for n, t in venv.tasks.items():
        assert (t.n_landmarks, t.horizon, t.bound) == (n, *preset_horizon_bound(n))
        assert (t.high_info_prob, t.high_info, t.motion_noise, t.init_info) == (0.5, 30.0, 0.2, 0.7)
