import dataclasses
import json

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO

from policies.experiments import train as train_script
from policies.joint_network import (
    OUTSIDE_TILE,
    POLICY,
    JointFeaturesExtractor,
    JointNetworkSettings,
    centre_on_agent,
    joint_policy_kwargs,
    map_side,
)
from policies.run import RunMismatch, TrainRun
from policies.run_folder import read_checkpoint_state
from policies.settings import PPOSettings
from policies.tasks.exploration import ExplorationOptions, validate
from policies.training import train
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


@pytest.mark.parametrize(("share", "centre"), [(True, False), (False, False), (True, True)])
def test_ppo_trains_saves_and_loads(tmp_path, share, centre):
    venv = ExplorationVecEnv(2)
    kwargs = joint_policy_kwargs(JointNetworkSettings(share_features_extractor=share, centre_on_agent=centre))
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


def test_centre_on_agent_shifts_the_agents_pixel_to_the_centre():
    image = torch.rand(3, 2, 15, 15)
    # Pixels of 2 m: the agent's pixels are (row, col) = (7, 7), (0, 14) and (3, 1).
    agent = torch.tensor([[15.5, 15.5], [29.9, 0.2], [3.0, 7.9]])
    out = centre_on_agent(image, agent, 2.0)
    assert out.shape == image.shape
    for b, (row, col) in enumerate([(7, 7), (0, 14), (3, 1)]):
        for di, dj in [(0, 0), (2, -1), (-7, 7), (7, -7)]:
            i, j = row + di, col + dj
            expected = image[b, :, i, j] if 0 <= i < 15 and 0 <= j < 15 else torch.tensor(OUTSIDE_TILE)
            torch.testing.assert_close(out[b, :, 7 + di, 7 + dj], expected)
    # The centred agent sees the map as it is; one far outside sees only the outside.
    torch.testing.assert_close(out[0], image[0])
    far = centre_on_agent(image[:1], torch.tensor([[-40.0, 100.0]]), 2.0)
    torch.testing.assert_close(far[0, 0], torch.zeros(15, 15))
    torch.testing.assert_close(far[0, 1], torch.ones(15, 15))


def test_agent_centred_extractor_follows_the_agent():
    space = observation_space(ExplorationConfig())
    kwargs = joint_policy_kwargs(JointNetworkSettings(centre_on_agent=True))["features_extractor_kwargs"]
    assert kwargs["centre_tile"] == 1.0
    torch.manual_seed(0)
    ext = JointFeaturesExtractor(space, **kwargs)
    plain = JointFeaturesExtractor(space, **joint_policy_kwargs()["features_extractor_kwargs"])
    assert ext.features_dim == plain.features_dim
    assert sum(p.numel() for p in ext.parameters()) == sum(p.numel() for p in plain.parameters())
    _, obs = _obs_batch(2)
    out = ext(obs)
    out.sum().backward()
    assert all(p.grad is not None for p in ext.parameters())
    # The same map seen from another pooled pixel gives other map features.
    moved = dict(obs, landmarks=obs["landmarks"].clone())
    moved["landmarks"][:, 0] += 4.0
    assert not torch.allclose(
        ext.map(moved["map"], moved["landmarks"][:, :2]), ext.map(obs["map"], obs["landmarks"][:, :2])
    )
    with pytest.raises(ValueError, match="agent's positions"):
        ext.map(obs["map"])
    with pytest.raises(ValueError, match="centre_on_agent"):
        JointNetworkSettings(centre_on_agent=1)


SMALL = PPOSettings(n_envs=2, n_steps=8, batch_size=16, n_epochs=1, eval_every=16, eval_episodes=2, checkpoint_every=16)


def test_library_loop_trains_the_exploration_kind_and_resumes(tmp_path):
    run = TrainRun(tmp_path / "run", ExplorationOptions(ExplorationConfig(rho=0.2)), 0, 32, SMALL)
    manifest = train(run, progress_bar=False, log_tensorboard=False)
    assert manifest["steps"] == 32 and manifest["rho"] == 0.2 and manifest["kind"] == "exploration"
    assert manifest["network"]["pool"] == 2 and json.loads(run.manifest.read_text())["commit"]
    state = read_checkpoint_state(run.checkpoint)
    assert state["run"]["kind"] == "exploration" and [e["steps"] for e in state["evaluations"]] == [16, 32]
    run = dataclasses.replace(run, total_steps=48)
    assert train(run, progress_bar=False)["steps"] == 48
    score = validate(PPO.load(run.best_model, device="cpu"), run.options.task, 2)
    assert set(score) == {"reward_mean", "reward_std", "reward_land", "reward_map", "coverage", "mae"}
    other = TrainRun(run.out, ExplorationOptions(ExplorationConfig(rho=1.0)), 0, 64, SMALL)
    with pytest.raises(RunMismatch, match="task.rho"):
        train(other, progress_bar=False)
    with pytest.raises(ValueError, match="ppo-joint"):
        TrainRun(run.out, ExplorationOptions(ExplorationConfig(), model="ppo-att"), 0, 64, SMALL)


FLAGS = ["--n-envs", "2", "--n-steps", "8", "--batch-size", "16", "--n-epochs", "1", "--eval-every", "16"]
FLAGS += ["--eval-episodes", "2", "--checkpoint-every", "16", "--no-progress", "--torch-threads", "1"]


@pytest.mark.training
def test_train_script_trains_exploration_and_refuses_changed_settings(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert train_script.main(["--task", "exploration", "--rho", "1.0", "--steps", "16", "--out", out, *FLAGS]) == 0
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["rho"] == 1.0 and "--task exploration" in manifest["command"]
    assert train_script.main(["--task", "exploration", "--rho", "0.2", "--steps", "32", "--out", out, *FLAGS]) == 2
    assert "--rho (checkpoint 1.0, now 0.2)" in capsys.readouterr().err
    assert manifest["network"]["centre_on_agent"] is False


@pytest.mark.training
def test_train_script_records_the_agent_centred_map(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert train_script.main(["--task", "exploration", "--steps", "16", "--out", out, "--centre-on-agent", *FLAGS]) == 0
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["network"]["centre_on_agent"] is True and "--centre-on-agent" in manifest["command"]
    model = PPO.load(tmp_path / "run" / "model.zip", device="cpu")
    assert model.policy.features_extractor.map.centre_tile == 1.0
    assert train_script.main(["--task", "exploration", "--steps", "32", "--out", out, *FLAGS]) == 2
    assert "--centre-on-agent (checkpoint True, now False)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (["--rho", "1.5"], "rho must be a number in \\[0, 1\\]"),
        (["--rho", "-0.1"], "rho must be a number in \\[0, 1\\]"),
        (["--tile", "0"], "tile size must be a finite number > 0"),
        (["--tile", "7"], "whole number of tiles"),
        (["--horizon", "5"], "for --task landmark only"),
        (["--model", "ppo-att"], "is a model of --task landmark"),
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
    assert train_script.main(["--centre-on-agent", "--out", str(tmp_path / "r"), *FLAGS]) == 2
    assert "--centre-on-agent are for --task exploration only" in capsys.readouterr().err


def test_benchmark_reports_exploration_against_landmark_training_in_one_run():
    from policies.experiments.benchmark import exploration_train_figures

    figures = exploration_train_figures(2048, threads=1, repeats=1)
    for key in ("exploration_train_steps_per_s", "landmark_train_steps_per_s_same_run", "exploration_train_ratio"):
        assert figures[key] > 0
    ratio = figures["landmark_train_steps_per_s_same_run"] / figures["exploration_train_steps_per_s"]
    assert figures["exploration_train_ratio"] == pytest.approx(ratio)
    assert "load average" in figures["uptime"] and len(figures["load_average_before"]) == 3


def test_extractor_reads_the_time_input(tmp_path):
    config = ExplorationConfig(time_input=True)
    ext = JointFeaturesExtractor(observation_space(config))
    venv = ExplorationVecEnv(3, config=config)
    venv.seed(0)
    obs = {k: torch.as_tensor(v) for k, v in venv.reset().items()}
    out = ext(obs)
    assert out.shape == (3, 64 + ext.map.out_dim + 1)
    torch.testing.assert_close(out[:, -1:], obs["time"])
    model = PPO(POLICY, venv, policy_kwargs=joint_policy_kwargs(), n_steps=8, batch_size=12, seed=0, device="cpu")
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip", device="cpu")
    later = {**{k: v.numpy() for k, v in obs.items()}, "time": np.zeros((3, 1), np.float32)}
    first = {k: v.numpy() for k, v in obs.items()}
    assert not np.allclose(
        loaded.policy.predict_values(loaded.policy.obs_to_tensor(first)[0]).detach().numpy(),
        loaded.policy.predict_values(loaded.policy.obs_to_tensor(later)[0]).detach().numpy(),
    )
    with pytest.raises(ValueError, match="optionally time"):
        JointFeaturesExtractor(spaces.Dict({"landmarks": observation_space(config)["landmarks"]}))


@pytest.mark.training
def test_train_script_records_the_time_input(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert train_script.main(["--task", "exploration", "--steps", "16", "--out", out, "--time-input", *FLAGS]) == 0
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["task"]["time_input"] is True and "--time-input" in manifest["command"]
    assert train_script.main(["--task", "exploration", "--steps", "32", "--out", out, *FLAGS]) == 2
    assert "--time-input (checkpoint True, now False)" in capsys.readouterr().err
    assert train_script.main(["--time-input", "--out", str(tmp_path / "r"), *FLAGS]) == 2
    assert "--time-input are for --task exploration only" in capsys.readouterr().err


def test_runs_from_before_the_later_switches_resume(tmp_path):
    """An exploration run whose identity predates time_input and centre_on_agent still matches when both are off."""
    from policies.run import LATER_OPTIONS, run_differences

    run = TrainRun(tmp_path, ExplorationOptions(ExplorationConfig()), 0, 16)
    identity = run.identity()
    assert "time_input" not in identity["task"] and "centre_on_agent" not in identity["network"]
    assert run_differences(identity, run.identity()) == []
    on = TrainRun(
        tmp_path,
        ExplorationOptions(ExplorationConfig(time_input=True), network=JointNetworkSettings(centre_on_agent=True)),
        0,
        16,
    )
    assert LATER_OPTIONS["task.time_input"] is False and LATER_OPTIONS["network.centre_on_agent"] is False
    assert sorted(k for k, _, _ in run_differences(identity, on.identity())) == [
        "network.centre_on_agent",
        "task.time_input",
    ]
