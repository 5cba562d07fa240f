import json

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO

from policies.experiments import train as train_script
from policies.exploration_training import validate
from policies.joint_network import POLICY, JointFeaturesExtractor, JointNetworkSettings, joint_policy_kwargs, map_side
from policies.training import PPOSettings, RunMismatch, TrainRun, read_checkpoint_state, train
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


@pytest.mark.parametrize("share", [True, False])
def test_ppo_trains_saves_and_loads(tmp_path, share):
    venv = ExplorationVecEnv(2)
    kwargs = joint_policy_kwargs(JointNetworkSettings(share_features_extractor=share))
    model = PPO(POLICY, venv, n_steps=8, batch_size=16, n_epochs=1, device="cpu", policy_kwargs=kwargs)
    shared = model.policy.pi_features_extractor is model.policy.vf_features_extractor
    assert shared == share
    model.learn(16)
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip", device="cpu")
    obs = venv.reset()
    np.testing.assert_allclose(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0], rtol=1e-6
    )


def test_default_network_pools_the_map_and_shares_the_extractor():
    net = JointNetworkSettings()
    assert net.pool == 2 and net.share_features_extractor
    ext = JointFeaturesExtractor(observation_space(ExplorationConfig()), channels=net.channels, pool=net.pool)
    assert isinstance(ext.map.cnn[0], torch.nn.AvgPool2d)
    with pytest.raises(ValueError, match="too small"):
        JointFeaturesExtractor(observation_space(ExplorationConfig()), pool=15)
    with pytest.raises(ValueError, match="pool"):
        JointNetworkSettings(pool=0)


SMALL = PPOSettings(n_envs=2, n_steps=8, batch_size=16, n_epochs=1, eval_every=16, eval_episodes=2, checkpoint_every=16)


def test_library_loop_trains_the_exploration_kind_and_resumes(tmp_path):
    run = TrainRun(tmp_path / "run", "ppo-joint", ExplorationConfig(rho=0.2), 0, 32, SMALL, kind="exploration")
    manifest = train(run, progress_bar=False, log_tensorboard=False)
    assert manifest["steps"] == 32 and manifest["rho"] == 0.2 and manifest["kind"] == "exploration"
    assert manifest["network"]["pool"] == 2 and json.loads(run.manifest.read_text())["commit"]
    state = read_checkpoint_state(run.checkpoint)
    assert state["run"]["kind"] == "exploration" and [e["steps"] for e in state["evaluations"]] == [16, 32]
    run.total_steps = 48
    assert train(run, progress_bar=False)["steps"] == 48
    score = validate(PPO.load(run.best_model, device="cpu"), run.task, 2)
    assert set(score) == {"reward_mean", "reward_std", "reward_land", "reward_map", "coverage", "mae"}
    other = TrainRun(run.out, "ppo-joint", ExplorationConfig(rho=1.0), 0, 64, SMALL, kind="exploration")
    with pytest.raises(RunMismatch, match="task.rho"):
        train(other, progress_bar=False)
    with pytest.raises(ValueError, match="ppo-joint"):
        TrainRun(run.out, "ppo-att", ExplorationConfig(), 0, 64, SMALL, kind="exploration")


FLAGS = ["--n-envs", "2", "--n-steps", "8", "--batch-size", "16", "--n-epochs", "1", "--eval-every", "16"]
FLAGS += ["--eval-episodes", "2", "--checkpoint-every", "16", "--no-progress", "--torch-threads", "1"]


def test_train_script_trains_exploration_and_refuses_changed_settings(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert train_script.main(["--task", "exploration", "--rho", "1.0", "--steps", "16", "--out", out, *FLAGS]) == 0
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["rho"] == 1.0 and "--task exploration" in manifest["command"]
    assert train_script.main(["--task", "exploration", "--rho", "0.2", "--steps", "32", "--out", out, *FLAGS]) == 2
    assert "--rho (checkpoint 1.0, now 0.2)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (["--rho", "1.5"], "rho must be a number in \\[0, 1\\]"),
        (["--rho", "-0.1"], "rho must be a number in \\[0, 1\\]"),
        (["--tile", "0"], "tile size must be a finite number > 0"),
        (["--tile", "7"], "whole number of tiles"),
        (["--horizon", "5"], "landmark task only"),
        (["--model", "ppo-att"], "trains ppo-joint"),
        (["--map-pool", "0"], "pool"),
    ],
)
def test_train_script_rejects_bad_exploration_settings(tmp_path, capsys, flags, match):
    out = tmp_path / "run"
    assert train_script.main(["--task", "exploration", "--out", str(out), *flags, *FLAGS]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert __import__("re").search(match, err), err
    assert not (out / "checkpoint.zip").exists()


def test_train_script_keeps_exploration_flags_off_the_landmark_task(tmp_path, capsys):
    assert train_script.main(["--rho", "0.5", "--out", str(tmp_path / "r"), *FLAGS]) == 2
    assert "--rho are for --task exploration only" in capsys.readouterr().err
    assert train_script.main(["--model", "ppo-joint", "--out", str(tmp_path / "r"), *FLAGS]) == 2


def test_benchmark_reports_exploration_against_landmark_training_in_one_run():
    from policies.experiments.benchmark import exploration_train_figures

    figures = exploration_train_figures(2048, threads=1, repeats=1)
    for key in ("exploration_train_steps_per_s", "landmark_train_steps_per_s_same_run", "exploration_train_ratio"):
        assert figures[key] > 0
    ratio = figures["landmark_train_steps_per_s_same_run"] / figures["exploration_train_steps_per_s"]
    assert figures["exploration_train_ratio"] == pytest.approx(ratio)
    assert "load average" in figures["uptime"] and len(figures["load_average_before"]) == 3
