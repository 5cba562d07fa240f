"""iCR restarts (best of K by the planning objective) and the iCR sensitivity sweep (policies.experiments.icr_sweep)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policies.episodes import EVAL_SEED, episode_seeds, generate_episode_sets
from policies.experiments import icr_sweep
from policies.planners import (
    ICR_BEST,
    ICRConfig,
    ICRPlanner,
    OnlineICRPlanner,
    icr_best_of,
    icr_optimize,
    make_planner,
    planning_objective,
)
from policies.rollouts import run_batch
from sim import observation as layout
from sim.config import TaskConfig

TINY = ["--landmarks", "3", "--episodes", "2", "--noise", "without", "--no-joint", "--timing-episodes", "1",
        "--init-range", "1", "--step-size", "0.005", "--iterations", "100", "--restarts", "1", "2"]  # fmt: skip


def _observations(seed: int = 0, b: int = 5, n: int = 3) -> tuple[TaskConfig, np.ndarray]:
    """A batch of start observations whose estimates lie within reach of the start."""
    rng = np.random.default_rng(seed)
    task = TaskConfig.preset(n, horizon=6)
    agent = rng.uniform(-2, 2, (b, 2))
    mean = agent[:, None] + rng.uniform(-6, 6, (b, n, 2))
    info = rng.uniform(0.3, 2.0, (b, n, 2))
    return task, layout.build(agent, info, mean)


def test_one_restart_is_the_papers_planner_exactly():
    """restarts=1 (the default) draws and ascends exactly what the single-start planner did."""
    task, obs = _observations()
    config = ICRConfig(iterations=30, online_iterations=7)
    agent, info, mean = layout.split(obs)
    scale = task.action_scale
    rng = np.random.default_rng(3)
    old = icr_optimize(rng.uniform(-scale, scale, (len(obs), task.horizon, 2)), agent, mean, info, task.sensor, 30,
                       config.step_size, scale)  # fmt: skip
    assert np.array_equal(ICRPlanner(task, config, seed=3).plan(obs), old)
    rng = np.random.default_rng(3)
    old_online = icr_optimize(rng.uniform(-scale, scale, (len(obs), task.horizon, 2)), agent, mean, info,
                              task.sensor, 7, config.step_size, scale)  # fmt: skip
    online = OnlineICRPlanner(task, config, seed=3)
    online(obs)
    assert np.array_equal(online._plan, old_online)


def test_best_of_k_beats_every_single_restart():
    """Brute force: ascend each restart on its own; the kept plan's J is the largest of them."""
    task, obs = _observations(seed=1)
    agent, info, mean = layout.split(obs)
    scale, k, iters, step = task.action_scale, 6, 40, 0.005
    initial = np.random.default_rng(2).uniform(-scale, scale, (len(obs), k, task.horizon, 2))
    controls, best, each = icr_best_of(initial, agent, mean, info, task.sensor, iters, step, scale)
    alone = np.stack(
        [
            planning_objective(
                icr_optimize(initial[:, r], agent, mean, info, task.sensor, iters, step, scale),
                agent,
                mean,
                info,
                task.sensor,
            )
            for r in range(k)
        ],
        axis=1,
    )
    np.testing.assert_allclose(each, alone, rtol=0, atol=1e-9)  # batching the restarts changes nothing
    assert np.all(best >= alone.max(axis=1) - 1e-9)
    assert np.all(best[:, None] >= each)
    np.testing.assert_allclose(planning_objective(controls, agent, mean, info, task.sensor), best, rtol=0, atol=1e-12)
    assert np.abs(controls).max() <= scale
    assert np.any(alone.max(axis=1) > alone[:, 0] + 1e-6)  # the restarts matter on this problem


def test_the_planner_keeps_its_best_restart_and_is_seeded():
    task, obs = _observations(seed=4)
    config = ICRConfig(iterations=20, restarts=5, init_range=0.5)
    planner = ICRPlanner(task, config, seed=9)
    plan = planner.plan(obs)
    assert planner.last_restart_objectives.shape == (len(obs), 5)
    assert np.array_equal(planner.last_objective, planner.last_restart_objectives.max(axis=1))
    agent, info, mean = layout.split(obs)
    np.testing.assert_allclose(planning_objective(plan, agent, mean, info, task.sensor), planner.last_objective)
    assert np.array_equal(ICRPlanner(task, config, seed=9).plan(obs), plan)
    assert not np.array_equal(ICRPlanner(task, config, seed=10).plan(obs), plan)
    draws = config.initial_controls(np.random.default_rng(0), 4, task.horizon, task.action_scale)
    assert draws.shape == (4, 5, task.horizon, 2) and np.abs(draws).max() <= 0.5 * task.action_scale
    fewer = ICRConfig(restarts=2, init_range=0.5).initial_controls(np.random.default_rng(0), 4, task.horizon, 3.0)
    assert np.array_equal(draws[:, :2], fewer)  # nested: the first K of a larger K
    best_of_2 = ICRPlanner(task, ICRConfig(iterations=20, restarts=2, init_range=0.5), seed=9)
    best_of_2.plan(obs)
    assert np.all(planner.last_objective >= best_of_2.last_objective)


def test_icr_best_is_a_planner_with_its_own_settings():
    task = TaskConfig.preset(3, horizon=4)
    eps = [{"landmarks": [[1.0, 0.0], [4.0, 2.0], [-3.0, 1.0]], "agent": [0.0, 0.0]}]
    planner = make_planner("icr-best", task, eps, seed=0, icr=ICRConfig(iterations=1))
    assert isinstance(planner, ICRPlanner) and planner.config == ICR_BEST and ICR_BEST.restarts > 1
    assert np.isfinite(run_batch(planner, task, eps, episode_seeds([0]))[0].reward)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"restarts": 0}, "restarts"), ({"init_range": 0.0}, "init_range"), ({"init_range": 1.5}, r"\(0, 1\]")],
)
def test_bad_icr_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ICRConfig(**kwargs)


def test_the_sweep_writes_its_tables_and_a_rerun_the_same_results(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert icr_sweep.main(["--out", str(out), *TINY]) == 0
    assert "[   2/2]" in capsys.readouterr().out
    doc = json.loads((out / "results.json").read_text())
    rows = doc["results"]
    assert [(r["restarts"], r["landmarks"], r["n_episodes"]) for r in rows] == [(1, 3, 2), (2, 3, 2)]
    assert all("decision_ms" not in r for r in rows)
    assert doc["selection_seed"] == icr_sweep.SELECTION_SEED and doc["best"]["config"]["restarts"] in (1, 2)
    assert rows[0]["objective_mean"] <= rows[1]["objective_mean"] + 1e-9  # restart 0 of K = 2 is the K = 1 plan
    timings = json.loads((out / "timings.json").read_text())["timings"]
    assert len(timings) == 2 and all(t["decision_ms"] > 0 for t in timings)
    table = (out / "results.md").read_text()
    assert "## restarts K" in table and "| 1 | 0.005 | 100 | 2 | 200 | w/o |" in table
    assert (out / "sensitivity.png").stat().st_size > 1000
    first = (out / "results.json").read_bytes()
    assert icr_sweep.main(["--out", str(out), *TINY]) == 0  # the same command replaces the folder
    assert (out / "results.json").read_bytes() == first


def test_selection_episodes_are_not_the_test_episodes():
    sets = icr_sweep.selection_sets([3], 3)
    test_like = generate_episode_sets([3], 3, icr_sweep.TEST_SEED)
    assert sets[3].episodes != test_like[3].episodes
    assert icr_sweep.selection_seeds(3)[0] != EVAL_SEED


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--step-size", "0"], "--step-size"),
        (["--step-size", "-0.1"], "--step-size"),
        (["--restarts", "0"], "--restarts"),
        (["--joint-restarts", "0"], "--joint-restarts"),
        (["--iterations", "2.5"], "--iterations"),
        (["--init-range", "1.5"], "--init-range"),
        (["--selection-seed", "2023"], "test episodes"),
        (["--budget", "1", "--iterations", "100", "--restarts", "2"], "budget"),
        (["--landmarks", "0"], "--landmarks"),
    ],
)
def test_bad_sweep_flags_fail_before_anything_is_written(tmp_path, capsys, flags, message):
    out = tmp_path / "sweep"
    argv = ["--out", str(out), "--landmarks", "3", "--episodes", "2", "--no-joint", *flags]
    assert icr_sweep.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_an_empty_grid_is_refused():
    with pytest.raises(ValueError, match="restarts needs at least one value"):
        icr_sweep.SweepGrid(restarts=())
    with pytest.raises(ValueError, match="joint_step_size"):
        icr_sweep.SweepGrid(joint_step_size=(0.0,))


def test_the_score_is_relative_to_the_papers_setting():
    paper = icr_sweep.setting_fields(icr_sweep.PAPER)
    other = ICRConfig(restarts=4)
    rows = [
        paper | {"landmarks": 3, "motion_noise": 0.0, "reward_mean": 10.0},
        paper | {"landmarks": 5, "motion_noise": 0.0, "reward_mean": 20.0},
        icr_sweep.setting_fields(other) | {"landmarks": 3, "motion_noise": 0.0, "reward_mean": 15.0},
        icr_sweep.setting_fields(other) | {"landmarks": 5, "motion_noise": 0.0, "reward_mean": 20.0},
        icr_sweep.setting_fields(other) | {"landmarks": 5, "motion_noise": 0.2, "reward_mean": 99.0},
    ]
    assert icr_sweep.score(rows, icr_sweep.PAPER) == 1.0
    assert icr_sweep.score(rows, other) == 1.25
    assert icr_sweep.select_best(rows, [icr_sweep.PAPER, other], budget=400)["config"]["restarts"] == 4
    assert icr_sweep.select_best(rows, [icr_sweep.PAPER, other], budget=100)["config"]["restarts"] == 1
    with pytest.raises(ValueError, match="budget"):
        icr_sweep.select_best(rows, [other], budget=100)
