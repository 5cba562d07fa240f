"""One PPO-att for any landmark count (ppo-att-any) and the 12- and 16-landmark presets."""

import json

import numpy as np
import pytest

from policies.checkpoints import ANY_COUNT_METHODS, LEARNED_METHODS, SEEDS, checkpoint_path, family_paths
from policies.episodes import (
    EPISODES_FILE,
    LARGE_COUNTS,
    LARGE_EPISODES_FILE,
    LARGE_TEST_SEED,
    PRETRAINED_DIR,
    TEST_SEED,
    episode_document,
    generate_episode_sets,
    load_episode_file,
)
from sim.config import PRESETS, TaskConfig, preset_horizon_bound
from sim.landmark_env import LandmarkLocalization2DEnv, observation_space


def test_large_presets_keep_the_8_landmark_density_and_time_per_landmark():
    assert PRESETS[12] == (27, 14.697) and PRESETS[16] == (36, 16.971)
    h8, b8 = PRESETS[8]
    for n in (12, 16):
        horizon, bound = preset_horizon_bound(n)
        assert horizon / n == pytest.approx(h8 / 8)
        assert n / (2 * bound) ** 2 == pytest.approx(8 / (2 * b8) ** 2, rel=1e-4)
    # the counts between are interpolated, and grow with the count
    assert [preset_horizon_bound(n) for n in (9, 10, 11)] == [(20, 12.674), (22, 13.348), (25, 14.023)]
    assert [preset_horizon_bound(n) for n in (13, 14, 15)] == [(29, 15.265), (32, 15.834), (34, 16.402)]
    steps = [preset_horizon_bound(n) for n in range(8, 21)]
    assert all(a[0] < b[0] and a[1] < b[1] for a, b in zip(steps, steps[1:], strict=False))
    # the paper's presets and the counts below 8 are unchanged
    assert [preset_horizon_bound(n) for n in (2, 3, 4, 5, 6, 7, 8)] == [
        (4, 7.0), (8, 8.0), (12, 9.0), (15, 10.0), (16, 10.667), (17, 11.333), (18, 12.0)
    ]  # fmt: skip


@pytest.mark.parametrize("n", [12, 16])
def test_large_presets_give_a_valid_task_whose_observations_stay_in_bounds(n):
    task = TaskConfig.preset(n)
    assert TaskConfig.preset(8).for_landmark_count(n) == task
    space = observation_space(task)
    assert space.shape == (2 + 4 * n,) and np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    env = LandmarkLocalization2DEnv(task=task)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(task.horizon):
        assert space.contains(obs)
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2))
    assert space.contains(obs) and (terminated or truncated)


def test_committed_episode_files_equal_their_seeded_draws():
    large = load_episode_file(LARGE_EPISODES_FILE)
    assert tuple(large) == LARGE_COUNTS
    assert large == generate_episode_sets(LARGE_COUNTS, 30, LARGE_TEST_SEED)
    assert {n: (s.horizon, s.bound) for n, s in large.items()} == {n: PRESETS[n] for n in LARGE_COUNTS}
    assert load_episode_file(EPISODES_FILE) == generate_episode_sets([3, 5, 8], 30, TEST_SEED)
    assert LARGE_TEST_SEED != TEST_SEED


def test_any_count_family_has_no_count_folder(tmp_path):
    assert "ppo-att-any" in ANY_COUNT_METHODS and "ppo-att-any" in LEARNED_METHODS
    for n in (3, 16, "3-5-8"):
        assert checkpoint_path("ppo-att-any", n, 10, tmp_path) == tmp_path / "ppo-att-any" / "seed10" / "model.zip"
    assert family_paths(tmp_path, "ppo-att-any", 12, SEEDS) == [
        tmp_path / "ppo-att-any" / f"seed{s}" / "model.zip" for s in SEEDS
    ]
    assert checkpoint_path("ppo-att", 5, 0, tmp_path) == tmp_path / "ppo-att" / "n5" / "seed0" / "model.zip"


@pytest.fixture(scope="module")
def tiny_any_root(tmp_path_factory):
    """A tiny mixed-count PPO-att (2 and 3 landmarks, a few steps) saved as every seed of ppo-att-any."""
    from policies.run import TrainRun
    from policies.run_folder import export_run
    from policies.settings import PPOSettings
    from policies.tasks.landmark import LandmarkOptions
    from policies.training import train

    base = tmp_path_factory.mktemp("any")
    settings = PPOSettings(
        n_envs=4, n_steps=16, batch_size=64, n_epochs=1, eval_every=128, eval_episodes=2, checkpoint_every=128
    )
    run = TrainRun(
        base / "run", LandmarkOptions("ppo-att", TaskConfig.preset(3), landmark_counts=(2, 3)), 0, 128, settings
    )
    train(run, resume=False, progress_bar=False, log_tensorboard=False)
    root = base / "ckpt"
    for seed in SEEDS:
        export_run(base / "run", checkpoint_path("ppo-att-any", 3, seed, root))
    return root


def test_a_tiny_mixed_model_runs_16_landmarks_through_evaluate(tmp_path, tiny_any_root):
    from policies.experiments import evaluate

    episodes = tmp_path / "episodes.json"
    episodes.write_text(json.dumps(episode_document(generate_episode_sets([16, 3], 3, seed=5))))
    out = tmp_path / "out"
    argv = ["--episodes", episodes, "--models", "ppo-att-any", "--checkpoints", tiny_any_root, "--out", out]
    assert evaluate.main(list(map(str, argv))) == 0
    rows = {r["landmarks"]: r for r in json.loads((out / "results.json").read_text())["results"]}
    assert set(rows) == {3, 16}
    for n, row in rows.items():
        assert row["model"] == "ppo-att-any" and row["train_landmarks"] == "2-3" and len(row["episodes"]) == 3
        assert np.isfinite(row["reward_mean"]) and row["reward_mean"] > 0, n
    assert (out / "trajectories_ppo-att-any_n16.png").is_file()


def test_a_tiny_mixed_model_is_a_table1_method_on_16_landmarks(tmp_path, tiny_any_root):
    from policies.experiments import table1

    episodes = tmp_path / "episodes.json"
    episodes.write_text(json.dumps(episode_document(generate_episode_sets([16], 3, seed=6))))
    out = tmp_path / "out"
    argv = ["--episodes", episodes, "--out", out, "--checkpoints", tiny_any_root, "--methods", "ppo-att-any",
            "random", "--noise", "without", "--timing-episodes", "1"]  # fmt: skip
    assert table1.main(list(map(str, argv))) == 0
    rows = json.loads((out / "results.json").read_text())["results"]
    assert [(r["method"], r["landmarks"], r["n_episodes"]) for r in rows] == [("ppo-att-any", 16, 3), ("random", 16, 3)]


def test_missing_any_count_family_is_one_clear_error(tmp_path, capsys):
    from policies.experiments import evaluate

    episodes = tmp_path / "episodes.json"
    episodes.write_text(json.dumps(episode_document(generate_episode_sets([16], 2, seed=5))))
    out = tmp_path / "o"
    argv = ["--episodes", episodes, "--models", "ppo-att-any", "--checkpoints", tmp_path / "none", "--out", out]
    assert evaluate.main(list(map(str, argv))) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ppo-att-any/seed0/model.zip" in err
    assert not out.exists()


def test_committed_any_count_family_loads_for_every_count():
    from policies.checkpoints import load_family, read_manifest

    for n in (2, 3, 8, 12, 16):
        models = load_family(PRETRAINED_DIR, "ppo-att-any", n, SEEDS, observation_space(TaskConfig.preset(n)))
        assert len(models) == len(SEEDS)
    for path in family_paths(PRETRAINED_DIR, "ppo-att-any", 16, SEEDS):
        assert read_manifest(path)["landmark_counts"] == list(range(2, 13))


def test_pretrained_sweep_rebuilds_the_committed_any_count_runs():
    """pretrained.toml's ppo-att-any trials train what each committed manifest's command trained."""
    import shlex
    from pathlib import Path

    from policies.checkpoints import read_manifest
    from policies.experiments.train import parse_args, run_from_args
    from policies.sweeps import load_sweep

    sweep = load_sweep(Path(__file__).resolve().parents[1] / "scripts" / "sweeps" / "pretrained.toml")
    trials = {t.seed: t for t in sweep.trials if t.family == "ppo-att-any"}
    assert sorted(trials) == sorted(SEEDS)
    for seed, path in zip(SEEDS, family_paths(PRETRAINED_DIR, "ppo-att-any", 16, SEEDS), strict=True):
        manifest = read_manifest(path)
        recorded = run_from_args(parse_args(shlex.split(manifest["command"])[2:]), manifest["command"])
        mine = trials[seed].run("runs")
        assert mine.identity() == recorded.identity()
        assert manifest["count_input"] is True and manifest["count_sampling"] == "step"
        assert read_manifest(path)["seed"] == seed


def test_each_any_count_manifest_names_a_commit_with_the_count_input_it_trained_with():
    """A manifest whose commit lacks --count-input says so and names the commit that has it."""
    import re
    import subprocess
    from pathlib import Path

    from policies.checkpoints import read_manifest

    root = Path(__file__).resolve().parents[1]

    def has_count_input(sha: str) -> bool | None:
        shown = subprocess.run(
            ["git", "show", f"{sha}:policies/experiments/train.py"], cwd=root, capture_output=True, text=True
        )
        return None if shown.returncode else "--count-input" in shown.stdout

    for path in family_paths(PRETRAINED_DIR, "ppo-att-any", 16, SEEDS):
        manifest = read_manifest(path, required=True)
        assert "--count-input" in manifest["command"]
        commit = manifest["commit"].removesuffix("-dirty")
        recorded = has_count_input(commit)
        if recorded is None:
            pytest.skip("the git history is not available (a shallow or exported copy)")
        if recorded:
            continue
        named = [sha for sha in re.findall(r"\b[0-9a-f]{40}\b", manifest.get("commit_note", "")) if sha != commit]
        assert named, f"{path}: commit {commit} lacks --count-input and the manifest's commit_note names no other"
        assert has_count_input(named[-1]), f"{path}: the commit its note names lacks --count-input too"


def test_a_mixed_model_acts_the_same_on_padded_and_unpadded_observations(tiny_any_root):
    from policies.checkpoints import load_policy
    from policies.rollouts import pad_observations
    from sim.vec_env import LandmarkVecEnv

    path = checkpoint_path("ppo-att-any", 3, 0, tiny_any_root)
    obs = LandmarkVecEnv(5, task=TaskConfig.preset(2)).reset()
    padded = pad_observations(obs, 16)
    small = load_policy(path, observation_space(TaskConfig.preset(2)))
    large = load_policy(path, observation_space(TaskConfig.preset(16)))
    a = small.predict(obs, deterministic=True)[0]
    b = large.predict(padded, deterministic=True)[0]
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert large.observation_space.shape == (2 + 4 * 16,)
