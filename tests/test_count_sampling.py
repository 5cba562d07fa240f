"""Mixed-count training options: the count draw (per episode, the default, or per step ∝ 1/horizon)
and per-count advantage normalization."""

import numpy as np
import pytest
from gymnasium.utils import seeding

from policies.experiments import train as train_cli
from policies.run import RunMismatch, TrainRun
from policies.settings import PPOSettings
from policies.sweeps import SweepError, load_sweep, parse_sweep
from policies.tasks.landmark import LandmarkOptions, PerCountAdvantages, normalize_per_group
from policies.training import train
from sim import observation as layout
from sim.config import TaskConfig, preset_horizon_bound
from sim.vec_env import COUNT_SAMPLINGS, LandmarkVecEnv, count_probabilities

COUNTS = tuple(range(2, 13))
TINY = PPOSettings(
    n_envs=4, n_steps=32, batch_size=128, n_epochs=1, eval_every=128, eval_episodes=2, checkpoint_every=128
)


def step_shares(sampling: str, n_envs: int = 64, steps: int = 700, seed: int = 3) -> np.ndarray:
    """Each count's share of the environment steps of ``steps`` batched steps under ``sampling``."""
    venv = LandmarkVecEnv(n_envs, task=TaskConfig.preset(12), landmark_counts=COUNTS, count_sampling=sampling)
    venv.seed(seed)
    venv.reset()
    rng = np.random.default_rng(0)
    tally = np.zeros(max(COUNTS) + 1)
    for _ in range(steps):
        np.add.at(tally, venv.mask.sum(axis=1), 1)
        venv.step(rng.uniform(-1, 1, (n_envs, 2)))
    return tally[list(COUNTS)] / tally.sum()


def test_count_probabilities():
    h = [4, 8, 27]
    np.testing.assert_allclose(count_probabilities(h, "episode"), [1 / 3] * 3)
    p = count_probabilities(h, "step")
    np.testing.assert_allclose(p.sum(), 1.0)
    np.testing.assert_allclose(p * h, np.full(3, (p * h)[0]))  # the same expected steps per count
    with pytest.raises(ValueError, match="count_sampling must be one of"):
        count_probabilities(h, "steps")
    with pytest.raises(ValueError, match="positive"):
        count_probabilities([4, 0], "step")


def test_step_sampling_gives_each_count_the_same_share_of_steps():
    horizons = np.array([preset_horizon_bound(n)[0] for n in COUNTS], dtype=float)
    step = step_shares("step")
    np.testing.assert_allclose(step, np.full(len(COUNTS), 1 / len(COUNTS)), atol=0.02)
    # The default's step shares follow the horizons (3 landmarks: ~4 %, 12: ~14 %).
    episode = step_shares("episode")
    np.testing.assert_allclose(episode, horizons / horizons.sum(), atol=0.02)
    assert step[1] > 1.8 * episode[1]  # 3 landmarks: about twice the steps under "step"


def test_default_keeps_the_original_uniform_draw():
    """The default draws each env's first count as ``rng.integers(K)`` from its seeded generator, as before."""
    task = TaskConfig.preset(12)
    default = LandmarkVecEnv(16, task=task, landmark_counts=COUNTS)
    explicit = LandmarkVecEnv(16, task=task, landmark_counts=COUNTS, count_sampling="episode")
    for venv in (default, explicit):
        venv.seed(7)
        venv.reset()
    expected = [COUNTS[seeding.np_random(7 + i)[0].integers(len(COUNTS))] for i in range(16)]
    assert default.mask.sum(axis=1).tolist() == expected == explicit.mask.sum(axis=1).tolist()
    np.testing.assert_array_equal(default.landmarks, explicit.landmarks)


def test_run_identity_manifest_and_refused_resume(tmp_path):
    task = TaskConfig.preset(3)
    old = TrainRun(tmp_path / "run", LandmarkOptions("ppo-att", task, landmark_counts=(2, 3)), 0, 128, TINY)
    assert "count_sampling" not in old.identity()  # runs from before the option resume unchanged
    step = TrainRun(
        tmp_path / "run", LandmarkOptions("ppo-att", task, landmark_counts=(2, 3), count_sampling="step"), 0, 128, TINY
    )
    assert step.identity()["count_sampling"] == "step"
    manifest = train(old, resume=False, progress_bar=False, log_tensorboard=False)
    assert manifest["count_sampling"] == "episode"
    with pytest.raises(RunMismatch) as info:
        train(step, progress_bar=False, log_tensorboard=False)
    assert [k for k, _, _ in info.value.differences] == ["count_sampling"]
    with pytest.raises(ValueError, match="several landmark counts"):
        TrainRun(tmp_path / "one", LandmarkOptions("ppo-att", task, count_sampling="step"), 0, 128, TINY)
    with pytest.raises(ValueError, match="count sampling must be one of"):
        TrainRun(
            tmp_path / "bad", LandmarkOptions("ppo-att", task, landmark_counts=(2, 3), count_sampling="x"), 0, 128, TINY
        )


def test_cli_flag_reaches_the_run_and_is_refused_where_it_does_not_apply(tmp_path, capsys):
    args = train_cli.parse_args(["--landmarks", "2", "3", "--count-sampling", "step", "--out", str(tmp_path / "r")])
    run = train_cli.run_from_args(args, "cmd")
    assert run.options.count_sampling == "step" and run.options.landmark_counts == (2, 3)
    assert (
        train_cli.run_from_args(train_cli.parse_args(["--landmarks", "2", "3"]), "cmd").options.count_sampling
        == "episode"
    )
    assert set(COUNT_SAMPLINGS) == {"episode", "step"}
    for argv in (
        ["--landmarks", "3", "--count-sampling", "step"],
        ["--task", "exploration", "--count-sampling", "step"],
    ):
        code = train_cli.main([*argv, "--out", str(tmp_path / "never"), "--steps", "64"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and "\n" not in err and ("several landmark counts" in err or "--count-sampling" in err), err
        assert not (tmp_path / "never").exists()


def test_sweep_task_option():
    data = {
        "sweep": {"name": "s", "steps": 128},
        "family": [{"name": "f", "model": "ppo-att", "landmarks": [[2, 3]], "task": {"count_sampling": "step"}}],
    }
    (trial,) = parse_sweep(data).trials
    run = trial.run("runs")
    assert run.options.count_sampling == "step" and "--count-sampling step" in run.command
    data["family"][0]["task"]["count_sampling"] = "often"
    with pytest.raises(SweepError, match="count_sampling"):
        parse_sweep(data)


def test_normalize_per_group():
    rng = np.random.default_rng(0)
    groups = rng.choice([3, 5, 12], size=(32, 8))
    adv = rng.normal(0, 1, (32, 8)) * np.where(groups == 3, 0.1, 5.0) + np.where(groups == 12, 4.0, 0.0)
    out = normalize_per_group(adv, groups)
    assert out.shape == adv.shape
    for g in (3, 5, 12):
        np.testing.assert_allclose([out[groups == g].mean(), out[groups == g].std()], [0.0, 1.0], atol=1e-6)
        a = adv[groups == g]
        np.testing.assert_allclose(out[groups == g], (a - a.mean()) / a.std(), rtol=1e-6)
    assert normalize_per_group(np.array([2.0, 1.0, 3.0]), np.array([1, 2, 2])).tolist()[0] == 0.0


def test_per_count_advantages_reach_the_update(tmp_path, monkeypatch):
    """With advantage_norm="count", each count's advantages are normalized before PPO's update."""
    seen = []
    real = PerCountAdvantages._on_rollout_end

    def spy(self):
        real(self)
        buffer = self.model.rollout_buffer
        counts = layout.padding_mask(layout.split(buffer.observations).info).sum(axis=-1)
        seen.append(
            {
                int(n): (buffer.advantages[counts == n].mean(), buffer.advantages[counts == n].std())
                for n in np.unique(counts)
            }
        )

    monkeypatch.setattr(PerCountAdvantages, "_on_rollout_end", spy)
    run = TrainRun(
        tmp_path / "run",
        LandmarkOptions("ppo-att", TaskConfig.preset(3), landmark_counts=(2, 3), advantage_norm="count"),
        0,
        128,
        TINY,
    )
    assert run.identity()["advantage_norm"] == "count"
    manifest = train(run, resume=False, progress_bar=False, log_tensorboard=False)
    assert manifest["advantage_norm"] == "count" and seen and set(seen[0]) == {2, 3}
    for stats in seen:
        for mean, std in stats.values():
            assert abs(mean) < 1e-5 and abs(std - 1.0) < 1e-4
    plain = TrainRun(
        tmp_path / "run", LandmarkOptions("ppo-att", TaskConfig.preset(3), landmark_counts=(2, 3)), 0, 128, TINY
    )
    assert "advantage_norm" not in plain.identity()
    with pytest.raises(RunMismatch) as info:
        train(plain, progress_bar=False, log_tensorboard=False)
    assert [k for k, _, _ in info.value.differences] == ["advantage_norm"]
    with pytest.raises(ValueError, match="several landmark counts"):
        TrainRun(
            tmp_path / "one", LandmarkOptions("ppo-att", TaskConfig.preset(3), advantage_norm="count"), 0, 128, TINY
        )
    args = train_cli.parse_args(["--landmarks", "2", "3", "--advantage-norm", "count"])
    assert train_cli.run_from_args(args, "cmd").options.advantage_norm == "count"


def test_count_input_is_a_mixed_count_run_option(tmp_path):
    run = TrainRun(
        tmp_path / "run",
        LandmarkOptions("ppo-att", TaskConfig.preset(3), landmark_counts=(2, 3), count_input=True),
        0,
        128,
        TINY,
    )
    assert run.identity()["count_input"] is True
    manifest = train(run, resume=False, progress_bar=False, log_tensorboard=False)
    assert manifest["count_input"] is True
    plain = TrainRun(
        tmp_path / "run", LandmarkOptions("ppo-att", TaskConfig.preset(3), landmark_counts=(2, 3)), 0, 128, TINY
    )
    assert "count_input" not in plain.identity()  # runs from before the option resume unchanged
    with pytest.raises(RunMismatch) as info:
        train(plain, progress_bar=False, log_tensorboard=False)
    assert [k for k, _, _ in info.value.differences] == ["count_input"]
    with pytest.raises(ValueError, match="several landmark counts"):
        TrainRun(tmp_path / "one", LandmarkOptions("ppo-att", TaskConfig.preset(3), count_input=True), 0, 128, TINY)
    args = train_cli.parse_args(["--landmarks", "2", "3", "--count-input"])
    assert train_cli.run_from_args(args, "cmd").options.count_input
    assert not train_cli.run_from_args(train_cli.parse_args(["--landmarks", "2", "3"]), "cmd").options.count_input
    with pytest.raises(ValueError, match="for --task landmark only"):
        train_cli.run_from_args(train_cli.parse_args(["--task", "exploration", "--count-input"]), "cmd")


def test_count_input_in_a_sweep_file(tmp_path):
    path = tmp_path / "s.toml"
    body = (
        '[sweep]\nname = "c"\nsteps = 128\n'
        '[[family]]\nname = "f"\nmodel = "ppo-att"\nlandmarks = [[2, 3]]\nseeds = [0]\n'
    )
    path.write_text(body + "task = { count_input = true }\n")
    (trial,) = load_sweep(path).trials
    assert trial.run("runs").options.count_input and "--count-input" in trial.train_args("out")
    path.write_text(body + 'task = { count_input = "yes" }\n')
    with pytest.raises(SweepError, match="count_input"):
        load_sweep(path)
