import json

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO

from policies.exploration_training import ExplorationRun, train_exploration, validate
from policies.joint_network import POLICY, JointFeaturesExtractor, joint_policy_kwargs, map_side
from policies.training import PPOSettings
from sim.exploration_env import ExplorationConfig, ExplorationVecEnv, observation_space


def _obs_batch(b=4):
    venv = ExplorationVecEnv(b)
    venv.seed(0)
    obs = venv.reset()
    return venv, {k: torch.as_tensor(v) for k, v in obs.items()}


def test_extractor_branches_and_output():
    space = observation_space(ExplorationConfig())
    ext = JointFeaturesExtractor(space)
    _, obs = _obs_batch()
    out = ext(obs)
    assert out.shape == (4, ext.features_dim) == (4, 64 + ext.map.out_dim)
    # The attention network's last layer is gone: no parameters left unused.
    assert ext.landmark.net.head2 is None
    out.sum().backward()
    assert all(p.grad is not None for p in ext.parameters())


def test_map_branch_sees_the_map():
    space = observation_space(ExplorationConfig())
    ext = JointFeaturesExtractor(space)
    _, obs = _obs_batch(1)
    changed = dict(obs, map=torch.rand_like(obs["map"]))
    assert not torch.allclose(ext(obs)[:, 64:], ext(changed)[:, 64:])
    torch.testing.assert_close(ext(obs)[:, :64], ext(changed)[:, :64])


def test_map_side_rejects_non_square():
    assert map_side(spaces.Box(0, 1, (2 * 900,))) == 30
    with pytest.raises(ValueError, match="2·H·W"):
        map_side(spaces.Box(0, 1, (2 * 10,)))


def test_ppo_trains_saves_and_loads(tmp_path):
    venv = ExplorationVecEnv(2)
    model = PPO(POLICY, venv, n_steps=8, batch_size=16, n_epochs=1, device="cpu", policy_kwargs=joint_policy_kwargs())
    assert model.policy.pi_features_extractor is not model.policy.vf_features_extractor  # separate actor, critic
    model.learn(16)
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip", device="cpu")
    obs = venv.reset()
    np.testing.assert_allclose(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0], rtol=1e-6
    )


def test_training_writes_manifest_and_resumes(tmp_path):
    settings = PPOSettings(
        n_envs=2, n_steps=8, batch_size=16, n_epochs=1, eval_every=16, eval_episodes=2, checkpoint_every=16
    )
    run = ExplorationRun(tmp_path / "run", ExplorationConfig(rho=0.2), seed=0, total_steps=32, settings=settings)
    manifest = train_exploration(run)
    assert manifest["steps"] == 32 and manifest["rho"] == 0.2 and manifest["seed"] == 0
    for f in (run.checkpoint, run.best_model, run.manifest, run.state_file):
        assert f.is_file()
    assert json.loads(run.manifest.read_text())["commit"]
    run.total_steps = 48
    assert train_exploration(run)["steps"] == 48
    score = validate(PPO.load(run.best_model, device="cpu"), run.config, 2)
    assert set(score) == {"reward_mean", "reward_land", "reward_map", "coverage", "mae"}
