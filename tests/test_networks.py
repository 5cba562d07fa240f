"""The attention policy serves any landmark count and ignores landmark order."""

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from policies.networks import AttentionNetwork, InputScaling, policy_class, policy_kwargs, split_landmarks
from sim import observation as layout
from sim.config import TaskConfig
from sim.landmark_env import observation_space
from sim.vec_env import LandmarkVecEnv


def permute_landmarks(obs, perm):
    agent, info, mean = layout.split(obs)
    return layout.build(agent, info[:, perm], mean[:, perm])


@pytest.fixture(scope="module")
def att_model():
    env = LandmarkVecEnv(2, n_landmarks=5)
    return PPO(
        policy_class("ppo-att"),
        env,
        seed=0,
        device="cpu",
        policy_kwargs=policy_kwargs("ppo-att"),
        n_steps=16,
        batch_size=32,
    )


def sample_obs(n, count=6, seed=0):
    venv = LandmarkVecEnv(count, n_landmarks=n)
    venv.seed(seed)
    obs = venv.reset()
    for _ in range(3):
        obs, *_ = venv.step(np.random.default_rng(seed).uniform(-1, 1, (count, 2)))
    return obs


def test_split_landmarks_layout():
    obs = torch.arange(layout.observation_size(3), dtype=torch.float32)[None] + 1
    agent, lm, mask = split_landmarks(obs, InputScaling(position_scale=1.0, log_info=False, relative=False))
    assert agent.tolist() == [[1, 2]]
    # landmark j: (mu_x, mu_y, Y_xx, Y_yy)
    assert lm[0, 0].tolist() == [9, 10, 3, 4]
    assert lm[0, 2].tolist() == [13, 14, 7, 8]
    assert mask.tolist() == [[True, True, True]]


def test_permuting_landmarks_keeps_the_action(att_model):
    obs = sample_obs(5)
    perm = np.array([3, 0, 4, 1, 2])
    a, _ = att_model.predict(obs, deterministic=True)
    b, _ = att_model.predict(permute_landmarks(obs, perm), deterministic=True)
    np.testing.assert_allclose(a, b, atol=1e-5)
    v1 = att_model.policy.predict_values(torch.as_tensor(obs))
    v2 = att_model.policy.predict_values(torch.as_tensor(permute_landmarks(obs, perm)))
    torch.testing.assert_close(v1, v2, atol=1e-5, rtol=1e-5)


def test_five_landmark_model_runs_on_eight(att_model, tmp_path):
    from policies.checkpoints import load_policy

    att_model.save(tmp_path / "m.zip")
    model = load_policy(tmp_path / "m.zip", observation_space(TaskConfig.preset(8)))
    obs = sample_obs(8)
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (6, 2)
    # The loaded, re-spaced model is the trained network: same actions as the original on 8 landmarks.
    with torch.no_grad():
        direct = att_model.policy._predict(torch.as_tensor(obs), deterministic=True).numpy()
    np.testing.assert_allclose(actions, np.clip(direct, -1, 1), atol=1e-6)
    # ... and it reads all 8 landmarks: dropping the last three changes the actions.
    agent, info, mean = layout.split(obs)
    with torch.no_grad():
        fewer = model.policy._predict(
            torch.as_tensor(layout.build(agent, info[:, :5], mean[:, :5])), deterministic=True
        )
    assert np.abs(np.clip(fewer.numpy(), -1, 1) - actions).max() > 1e-4


def test_mlp_cannot_serve_other_counts(tmp_path):
    from policies.checkpoints import load_policy

    env = LandmarkVecEnv(2, n_landmarks=3)
    model = PPO("MlpPolicy", env, device="cpu", policy_kwargs=policy_kwargs("ppo-mlp"), n_steps=16, batch_size=32)
    model.save(tmp_path / "mlp.zip")
    with pytest.raises(ValueError, match="MLP policy trained on 3 landmarks"):
        load_policy(tmp_path / "mlp.zip", observation_space(TaskConfig.preset(5)))
    with pytest.raises(ValueError, match="does not exist"):
        load_policy(tmp_path / "missing.zip")


def test_attention_network_matches_spec_shapes():
    net = AttentionNetwork(groups=2)
    size = layout.observation_size(5)
    e_x, w, e_l = net.attention(torch.rand(4, size) + 0.5)
    assert e_x.shape == (2, 4, 32) and w.shape == (2, 4, 5) and e_l.shape == (2, 4, 5, 32)
    torch.testing.assert_close(w.sum(-1), torch.ones(2, 4))
    assert net(torch.rand(4, size) + 0.5).shape == (2, 4, 64)


def test_actor_and_critic_are_separate_networks(att_model):
    obs = torch.as_tensor(sample_obs(5))
    ext = att_model.policy.mlp_extractor
    pi, vf = ext(obs)
    torch.testing.assert_close(ext.forward_actor(obs), pi)
    torch.testing.assert_close(ext.forward_critic(obs), vf)
    # A gradient of the actor's latent reaches no critic weight.
    ext.zero_grad()
    ext.forward_actor(obs).sum().backward()
    for p in ext.parameters():
        assert p.grad[1].abs().max() == 0 and p.grad[0].abs().max() > 0
    with pytest.raises(ValueError, match="model"):
        policy_kwargs("ppo-gnn")


def duplicated(obs):
    """The same observations with every landmark given twice."""
    agent, info, mean = layout.split(obs)
    return layout.build(agent, np.concatenate([info, info], axis=1), np.concatenate([mean, mean], axis=1))


def test_only_the_count_input_tells_the_landmark_count():
    """The attention's weighted mean cannot tell n landmarks from 2n copies; the count input can."""
    torch.manual_seed(0)
    obs = sample_obs(3)
    paper, counted = AttentionNetwork(groups=2), AttentionNetwork(groups=2, count_input=True)
    once, twice = torch.as_tensor(obs), torch.as_tensor(duplicated(obs))
    torch.testing.assert_close(paper(twice), paper(once))
    assert (counted(twice) - counted(once)).abs().max() > 1e-4
    # Padding slots are not counted: a padded batch gives the unpadded outputs.
    torch.testing.assert_close(counted(torch.as_tensor(layout.pad(obs, 12))), counted(once))
    # The count enters the join as n / count_scale, a single extra input of the first head layer.
    assert counted.head1.weight.shape == (2, 2 * 32 + 1, 64) and paper.head1.weight.shape == (2, 2 * 32, 64)


def test_count_input_policy_kwargs_and_reload(tmp_path):
    assert policy_kwargs("ppo-att", count_input=True)["attention"]["count_input"] is True
    assert "count_input" not in policy_kwargs("ppo-att")["attention"]  # the paper's network, as before
    with pytest.raises(ValueError, match="count_input is for ppo-att"):
        policy_kwargs("ppo-mlp", count_input=True)
    env = LandmarkVecEnv(2, task=TaskConfig.preset(12), landmark_counts=(3, 12))
    model = PPO(
        policy_class("ppo-att"),
        env,
        seed=0,
        device="cpu",
        policy_kwargs=policy_kwargs("ppo-att", count_input=True),
        n_steps=16,
        batch_size=32,
    )
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip", device="cpu")  # no custom_objects
    obs = layout.pad(sample_obs(3), 12)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert loaded.policy.mlp_extractor.net.count_input
