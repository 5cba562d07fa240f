import json
from pathlib import Path

import numpy as np
import pytest
import torch

from policies.experiments.exploration import (
    EPISODES_FILE,
    LAYOUT_SEED,
    evaluate,
    generate_layouts,
    load_layouts,
    run_layouts,
    step_rewards,
)
from policies.exploration_baselines import (
    AMBIGUOUS_NAMES,
    METHODS,
    FrontierExplorer,
    GradientPlanConfig,
    GradientPlanner,
    JointGreedy,
    RecedingHorizonCEM,
    RecedingHorizonConfig,
    frontier_cells,
    joint_plan_objective_torch,
    make_baseline,
    predicted_plan_rewards,
    predicted_rewards,
    toward,
)
from policies.planners import RandomPolicy
from sim.exploration_env import ExplorationConfig, ExplorationVecEnv

ROOT = Path(__file__).resolve().parent.parent


def test_committed_layouts_are_the_seeded_draw():
    doc = json.loads(EPISODES_FILE.read_text())
    assert doc == json.loads(json.dumps(generate_layouts(30, LAYOUT_SEED)))
    layouts = load_layouts(EPISODES_FILE)
    assert len(layouts) == 30
    for ep in layouts:
        lm = np.asarray(ep["landmarks"])
        assert lm.shape == (5, 2) and np.all((lm >= 20) & (lm <= 25))
        assert np.all((np.asarray(ep["agent"]) >= 13) & (np.asarray(ep["agent"]) <= 17))


def test_load_layouts_rejects_bad_files(tmp_path):
    bad = tmp_path / "bad.json"
    episode = {"landmarks": [[1, 1]] * 5, "agent": [1, 1], "obstacles": [[0, 0, 40, 1]]}
    bad.write_text(json.dumps({"episodes": [episode]}))
    with pytest.raises(ValueError, match="outside the area"):
        load_layouts(bad)
    bad.write_text("{}")
    with pytest.raises(ValueError, match="episodes"):
        load_layouts(bad)


def test_frontier_cells_hand_made():
    est = np.zeros((5, 5), dtype=int)
    est[1:4, 1:4] = -1  # a known free 3x3 block in unknown space
    est[2, 2] = 1
    f = frontier_cells(est, min_size=1)
    expected = np.zeros((5, 5), dtype=bool)
    expected[1:4, 1:4] = True
    expected[2, 2] = False  # occupied
    np.testing.assert_array_equal(f, expected)
    # The ring is one 8-connected region of 8 tiles: dropped below min_size 9.
    assert not frontier_cells(est, min_size=9).any()
    assert not frontier_cells(np.full((4, 4), -1)).any()


def test_toward_is_full_speed():
    a = toward(np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([[3.0, 1.5], [1.0, 1.0]]), 3.0)
    np.testing.assert_allclose(a, [[1.0, 0.5], [0.0, 0.0]])


def _venv(n=2, rho=0.2, seed=0):
    venv = ExplorationVecEnv(n, config=ExplorationConfig(rho=rho), auto_reset=False)
    venv.seed(seed)
    venv.reset()
    return venv


def test_frontier_explorer_heads_for_the_frontier():
    venv = _venv()
    explorer = FrontierExplorer()
    venv.step(np.zeros((2, 2)))  # measure around the start
    targets = explorer.targets(venv)
    d = np.linalg.norm(targets - venv.state.agent, axis=-1)
    assert np.all(d > 0) and np.all(d < 3.5)
    before = venv.state.count.astype(bool).sum(axis=-1)
    venv.step(explorer(venv))
    assert np.all(venv.state.count.astype(bool).sum(axis=-1) > before)


def test_greedy_map_prediction_is_exact():
    venv = _venv(rho=0.0)
    greedy = JointGreedy()
    actions = greedy(venv)
    predicted = predicted_rewards(venv, greedy.candidates)
    best = predicted.max(axis=1)
    _, rewards, _, _ = venv.step(actions)
    np.testing.assert_allclose(rewards, best, rtol=1e-5)


def test_plan_prediction_of_the_map_is_exact_over_several_steps():
    venv = _venv(rho=0.0)
    plans = np.random.default_rng(3).uniform(-1.0, 1.0, size=(2, 4, 3, 2))
    predicted = predicted_plan_rewards(venv, plans)
    for c in range(plans.shape[1]):  # brute force: fly each plan and add up the rewards
        flown = _venv(rho=0.0)
        total = np.zeros(2)
        for k in range(plans.shape[2]):
            total += flown.step(plans[:, c, k])[1]
        np.testing.assert_allclose(predicted[:, c], total, rtol=1e-5)
    # The one-step prediction is the plan of one step.
    np.testing.assert_allclose(
        predicted_rewards(venv, plans[0, :, 0]),
        predicted_plan_rewards(venv, np.broadcast_to(plans[0, None, :, :1], (2, 4, 1, 2))),
    )


def test_receding_horizon_planner_starts_from_greedy_and_plans():
    venv = _venv(rho=0.2)
    cfg = RecedingHorizonConfig(plan_steps=3, samples=32, iterations=2)
    planner = RecedingHorizonCEM(cfg)
    actions = planner(venv)
    assert actions.shape == (2, 2) and np.all(np.abs(actions) <= 1.0)
    # The greedy action held for the plan is one of the samples, so the plan found is no worse.
    plans, values = RecedingHorizonCEM(cfg).plan(venv)
    np.testing.assert_allclose(plans[:, 0], actions)
    np.testing.assert_allclose(predicted_plan_rewards(venv, plans[:, None])[:, 0], values)
    held = np.repeat(JointGreedy()(venv)[:, None, None], 3, axis=2)
    assert np.all(values >= predicted_plan_rewards(venv, held)[:, 0] - 1e-12)
    # Near the end the plan shortens to the steps left.
    for _ in range(venv.config.horizon - 1):
        venv.step(np.zeros((2, 2)))
    assert planner(venv).shape == (2, 2)
    # The factory's planner is the seeded default one: it plans the same first action.
    expected = RecedingHorizonCEM(RecedingHorizonConfig(seed=5))(_venv(rho=0.2))
    np.testing.assert_allclose(make_baseline("receding-cem", seed=5)(_venv(rho=0.2)), expected)


def test_torch_plan_objective_is_the_chained_prediction():
    venv = _venv(rho=0.2)
    plans = np.random.default_rng(4).uniform(-1.2, 1.2, size=(2, 4, 5, 2))  # beyond the bounds: clipped
    torch_value = joint_plan_objective_torch(torch.tensor(plans), venv.state, venv.centres, venv.config)
    np.testing.assert_allclose(torch_value.numpy(), predicted_plan_rewards(venv, plans), rtol=1e-9)


@pytest.mark.slow  # end to end, several seconds: the fast tier keeps its time budget
def test_gradient_planner_starts_from_greedy_and_flies_its_plan():
    venv = _venv(rho=0.2)
    planner = GradientPlanner(GradientPlanConfig(starts=3, iterations=5))
    flight = planner.greedy_flight(venv)
    assert flight.shape == (2, venv.config.horizon, 2)
    np.testing.assert_allclose(flight[:, 0], JointGreedy()(venv))
    plans, values = planner.plan(venv)
    np.testing.assert_allclose(predicted_plan_rewards(venv, plans[:, None])[:, 0], values, rtol=1e-9)
    assert np.all(values >= predicted_plan_rewards(venv, flight[:, None])[:, 0] - 1e-9)
    first = planner(venv)
    np.testing.assert_allclose(first, planner.plans[:, 0])
    venv.step(first)
    np.testing.assert_allclose(planner(venv), planner.plans[:, 1])
    venv.t[1] = 5  # environments out of step: refused, not planned wrongly
    with pytest.raises(ValueError, match="start together"):
        planner(venv)
    expected = GradientPlanner(GradientPlanConfig(seed=5))(_venv(rho=0.2))
    np.testing.assert_allclose(make_baseline("joint-gradient-plan", seed=5)(_venv(rho=0.2)), expected)
    with pytest.raises(ValueError, match="starts"):
        GradientPlanConfig(starts=0)


@pytest.mark.parametrize(
    "field,value,match",
    [("samples", 0, "samples"), ("elite_fraction", 0.0, "elite"), ("plan_steps", 1.5, "plan_steps")],
)
def test_receding_horizon_config_rejects_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        RecedingHorizonConfig(**{field: value})


def test_greedy_exploits_at_rho_one_and_explores_below():
    layouts = load_layouts(EPISODES_FILE)[:4]
    exploit = run_layouts(make_baseline("joint-greedy"), ExplorationConfig(rho=1.0), layouts, "joint-greedy")
    explore = run_layouts(make_baseline("joint-greedy"), ExplorationConfig(rho=0.2), layouts, "joint-greedy")
    assert explore.coverage[:, -1].mean() > exploit.coverage[:, -1].mean()
    assert exploit.reward_land.mean() > explore.reward_land.mean()
    assert np.all(np.diff(explore.coverage, axis=1) >= 0)


def test_evaluate_rows():
    layouts = load_layouts(EPISODES_FILE)[:3]
    results = evaluate(layouts, ["random", "frontier"], [0.2])
    rows = [r.row() for r in results]
    keys = {"method", "rho", "coverage", "map_error", "mae", "reward_mean", "reward_land", "reward_map", "episodes"}
    assert all(keys <= set(row) for row in rows)
    assert [r["method"] for r in rows] == ["random", "frontier"] and rows[0]["episodes"] == 3
    for r in results:
        land, mapped = 0.2 * r.reward_land, 0.8 * ExplorationConfig().alpha_map * r.reward_map
        np.testing.assert_allclose(r.reward, land + mapped, rtol=1e-5)
        # The per-step terms add up to the episode sums, and weighted to the joint reward.
        assert r.land_steps.shape == r.map_steps.shape == (3, ExplorationConfig().horizon)
        np.testing.assert_allclose(r.land_steps.sum(axis=1), r.reward_land, rtol=1e-6)
        np.testing.assert_allclose(r.map_steps.sum(axis=1), r.reward_map, rtol=1e-6)
        np.testing.assert_allclose(step_rewards(r, ExplorationConfig()).sum(axis=1), r.reward, rtol=1e-5)


def test_paired_difference_hand_made():
    from policies.experiments.exploration import paired_difference

    # Differences 1, -1, 2: mean 2/3, sample std sqrt(7/3), so the standard error is sqrt(7/9).
    out = paired_difference([3.0, 1.0, 4.0], [2.0, 2.0, 2.0])
    assert out == {
        "diff_mean": pytest.approx(2 / 3, abs=1e-4),
        "diff_se": pytest.approx(np.sqrt(7 / 9), abs=1e-4),
        "wins": 2,
        "losses": 1,
        "episodes": 3,
    }
    assert paired_difference([1.0], [1.0]) == {"diff_mean": 0.0, "diff_se": 0.0, "wins": 0, "losses": 0, "episodes": 1}
    with pytest.raises(ValueError, match="same layouts"):
        paired_difference([1.0, 2.0], [1.0, 2.0, 3.0])


def test_paired_rows_set_each_policy_against_each_baseline_at_its_rho():
    from policies.experiments.exploration import ExplorationResult, paired_rows

    def result(method, rho, rewards):
        z = np.zeros((len(rewards), 1))
        return ExplorationResult(
            method, rho, z, z[:, 0], z[:, 0], z[:, 0], np.array(rewards), z[:, 0], z[:, 0], z, z, z, {}
        )

    results = [
        result("joint-greedy", 0.2, [2.0, 2.0]),
        result("random", 0.2, [0.0, 1.0]),
        result("ppo-joint", 0.2, [3.0, 1.0]),
        result("joint-greedy", 1.0, [5.0, 5.0]),
        result("ppo-joint", 1.0, [6.0, 7.0]),
    ]
    rows = paired_rows(results)
    assert [(r["method"], r["baseline"], r["rho"]) for r in rows] == [
        ("ppo-joint", "joint-greedy", 0.2),
        ("ppo-joint", "random", 0.2),
        ("ppo-joint", "joint-greedy", 1.0),
    ]
    assert rows[0]["diff_mean"] == 0.0 and (rows[0]["wins"], rows[0]["losses"]) == (1, 1)
    assert rows[1]["diff_mean"] == 1.5 and rows[1]["diff_se"] == 1.5  # differences 3 and 0
    assert rows[2]["diff_mean"] == 1.5 and rows[2]["wins"] == 2


def test_cli_writes_outputs(tmp_path, capsys):
    from policies.experiments.exploration_eval import main

    out = tmp_path / "eval"
    args = [
        "--out",
        str(out),
        "--limit",
        "3",
        "--methods",
        "random",
        "joint-greedy",
        "--rho",
        "0.2",
        "1.0",
        "--no-pretrained",
    ]
    assert main(args) == 0
    names = ("results.json", "results.md", "coverage.png", "reward_terms.png", "snapshots_random.png")
    for name in (*names, "snapshots_joint-greedy.png"):
        assert (out / name).is_file()
    doc = json.loads((out / "results.json").read_text())
    rows = doc["rows"]
    for terms, row in zip(doc["reward_terms_over_time"], rows, strict=True):
        assert len(terms["land"]) == len(terms["map"]) == len(terms["reward"]) == ExplorationConfig().horizon
        assert sum(terms["reward"]) == pytest.approx(row["reward_mean"], abs=1e-3)
    assert {(r["method"], r["rho"]) for r in rows} == {(m, r) for m in ("random", "joint-greedy") for r in (0.2, 1.0)}
    assert doc["paired"] == []  # baselines only: nothing to pair
    capsys.readouterr()
    assert main(["--out", str(out), "--model", "nonsense"]) == 2
    assert "NAME:RHO=PATH" in capsys.readouterr().err


@pytest.mark.parametrize("short,method", sorted(AMBIGUOUS_NAMES.items()))
def test_ambiguous_short_names_are_refused_with_the_exploration_method(short, method, tmp_path, capsys):
    from policies.experiments.exploration_eval import main

    assert method in METHODS and short not in METHODS
    with pytest.raises(ValueError, match=f"the exploration method is {method!r}"):
        make_baseline(short)
    assert main(["--out", str(tmp_path / "eval"), "--methods", short, "--no-pretrained"]) == 2
    err = capsys.readouterr().err
    assert "--methods" in err and repr(method) in err and not (tmp_path / "eval").exists()


def test_unknown_method_lists_the_exploration_methods():
    with pytest.raises(ValueError, match="joint-greedy, random, receding-cem"):
        make_baseline("oracle")


def test_random_is_the_landmark_tasks_rule_draw_for_draw():
    venv = _venv(rho=0.2)
    expected = RandomPolicy(seed=3)
    actor = make_baseline("random", seed=3)
    for _ in range(3):
        np.testing.assert_array_equal(actor(venv), expected(np.zeros((venv.num_envs, 1))))


def test_seed_models_run_their_shares_of_the_layouts():
    from policies.experiments.exploration import run_shares

    layouts = load_layouts(EPISODES_FILE)[:6]
    config = ExplorationConfig(rho=0.2)
    calls = []

    def actor(k):
        def act(venv):
            calls.append((k, venv.num_envs))
            return np.zeros((venv.num_envs, 2))

        return act

    joined = run_shares([actor(0), actor(1), actor(2)], config, layouts, "x")
    whole = run_shares([actor(9)], config, layouts, "x")
    assert {c for c in calls if c[0] != 9} == {(0, 2), (1, 2), (2, 2)}
    # Same actions, same noise seeds per layout: the shares join into the whole run.
    np.testing.assert_allclose(joined.reward, whole.reward)
    np.testing.assert_allclose(joined.map_error, whole.map_error)
