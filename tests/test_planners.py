"""Planners: the torch objective mirrors the numpy one, gradients, bounds, oracle, seeding."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.episodes import episode_seeds
from policies.planners import (
    PLANNERS,
    CEMConfig,
    GreedyConfig,
    GreedyPlanner,
    ICRConfig,
    ICRPlanner,
    OraclePlanner,
    cem_optimize,
    icr_optimize,
    make_planner,
    planning_objective,
    planning_objective_torch,
)
from policies.rollouts import run_batch
from sim import observation as layout
from sim.config import SensorConfig, TaskConfig
from sim.fov import probit, soft_visibility
from sim.fov_torch import probit_torch, soft_visibility_torch

FAST_ICR = ICRConfig(iterations=5, online_iterations=3)
FAST_CEM = CEMConfig(samples=40, iterations=5, populations=2, polish_iterations=5)
SENSORS = [SensorConfig(), SensorConfig(fov_shape="square", fov_size=1.5)]


def _case(rng: np.random.Generator, b: int = 4, h: int = 5, n: int = 3):
    """A random planning problem whose landmarks lie near the path, so gradients are not ~0."""
    agent = rng.uniform(-1, 1, (b, 2))
    controls = rng.uniform(-2, 2, (b, h, 2))
    path = agent[:, None] + np.cumsum(controls, axis=1)
    points = path[:, rng.integers(0, h, n)] + rng.uniform(-2.5, 2.5, (b, n, 2))
    info = rng.uniform(0.3, 5.0, (b, n, 2))
    return controls, agent, points, info


def _episodes(n: int = 3, count: int = 4, seed: int = 0) -> tuple[TaskConfig, list[dict]]:
    rng = np.random.default_rng(seed)
    task = TaskConfig.preset(n, horizon=5)
    eps = [
        {"landmarks": rng.uniform(-5, 5, (n, 2)).tolist(), "agent": rng.uniform(-2, 2, 2).tolist()}
        for _ in range(count)
    ]
    return task, eps


class Recorder:
    """Wraps an actor and keeps every action it returns."""

    def __init__(self, actor) -> None:
        self.actor, self.actions = actor, []

    def __call__(self, obs):
        a = self.actor(obs)
        self.actions.append(np.array(a))
        return a


class Replay:
    """A hand-written open-loop actor: the same control sequence for every episode."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions, self.k = np.asarray(actions, dtype=float), 0

    def __call__(self, obs):
        a = np.repeat(self.actions[self.k][None], len(obs), axis=0)
        self.k += 1
        return a


# -- one definition: torch mirrors numpy -------------------------------------------------
@pytest.mark.parametrize("sensor", SENSORS, ids=["disc", "square"])
def test_torch_formulas_equal_numpy(sensor):
    rng = np.random.default_rng(1)
    d = rng.uniform(-4, 6, 50)
    assert np.allclose(probit_torch(torch.tensor(d), 0.5, 2.0).numpy(), probit(d, 0.5, 2.0), rtol=0, atol=1e-14)
    agent, points = rng.uniform(-3, 3, (7, 2)), rng.uniform(-6, 6, (7, 4, 2))
    vis_t = soft_visibility_torch(torch.tensor(agent), torch.tensor(points), sensor).numpy()
    assert np.allclose(vis_t, soft_visibility(agent, points, sensor), rtol=0, atol=1e-14)
    controls, agent, points, info = _case(rng)
    ours = planning_objective_torch(*(torch.tensor(x) for x in (controls, agent, points, info)), sensor).numpy()
    assert np.allclose(ours, planning_objective(controls, agent, points, info, sensor), rtol=1e-12, atol=1e-12)


def test_objective_is_the_environment_reward_when_estimates_do_not_move():
    """With no measurement (landmarks far outside the hard FoV) the env's return is J(u) exactly."""
    from sim.vec_env import LandmarkVecEnv

    task = TaskConfig.preset(3, horizon=4)
    landmarks = [[6.0, 0.0], [0.0, 7.0], [-6.5, -6.5]]
    venv = LandmarkVecEnv(1, task=task, auto_reset=False)
    venv.set_options([{"landmarks": landmarks, "agent": [0.0, 0.0]}])
    venv.seed(3)
    venv.reset()
    mean0, info0 = venv.mean.copy(), venv.information.copy()
    actions = np.array([[0.3, 0.1], [-0.2, 0.2], [0.1, -0.4], [0.0, 0.2]])
    total = sum(float(venv.step(a[None])[1][0]) for a in actions)
    j = planning_objective(3.0 * actions[None], np.zeros((1, 2)), mean0, info0, task.sensor)
    assert total == pytest.approx(float(j[0]), rel=1e-5)


@pytest.mark.parametrize("sensor", SENSORS, ids=["disc", "square"])
def test_gradient_matches_finite_differences(sensor):
    controls, agent, points, info = _case(np.random.default_rng(2), b=2, h=4)
    u = torch.tensor(controls, requires_grad=True)
    j = planning_objective_torch(u, torch.tensor(agent), torch.tensor(points), torch.tensor(info), sensor)
    (grad,) = torch.autograd.grad(j.sum(), u)
    eps = 1e-6
    numeric = np.zeros_like(controls)
    for idx in np.ndindex(controls.shape):
        plus, minus = controls.copy(), controls.copy()
        plus[idx] += eps
        minus[idx] -= eps
        diff = planning_objective(plus, agent, points, info, sensor) - planning_objective(
            minus, agent, points, info, sensor
        )
        numeric[idx] = diff.sum() / (2 * eps)
    assert np.abs(numeric).max() > 0.1, "test case should have a non-trivial gradient"
    assert np.allclose(grad.numpy(), numeric, rtol=1e-5, atol=1e-6)


def test_icr_ascent_improves_and_stays_in_bounds():
    controls, agent, points, info = _case(np.random.default_rng(3))
    sensor = SensorConfig()
    before = planning_objective(controls, agent, points, info, sensor)
    after_u = icr_optimize(controls, agent, points, info, sensor, iterations=30, step_size=0.005, bound=3.0)
    assert np.all(planning_objective(after_u, agent, points, info, sensor) >= before - 1e-9)
    wild = icr_optimize(controls, agent, points, info, sensor, iterations=3, step_size=50.0, bound=3.0)
    assert np.abs(wild).max() <= 3.0


# -- the actors ----------------------------------------------------------------------------
class PlanRecorder(Recorder):
    """A :class:`Recorder` that also keeps the planner's unclipped plan after every call."""

    def __init__(self, actor) -> None:
        super().__init__(actor)
        self.plans = []

    def __call__(self, obs):
        a = super().__call__(obs)
        plan = getattr(self.actor, "_plan", None)
        self.plans.append(None if plan is None else plan.copy())
        return a


@pytest.mark.parametrize("name", PLANNERS)
def test_planners_execute_their_plans_within_the_action_bounds(name):
    """The actors clip what they return, so check what they *planned*: a plan that left the
    bounds would be scored by the objective but executed clipped, i.e. a different path."""
    _, eps = _episodes()
    task = TaskConfig.preset(3, horizon=5, motion_noise=0.2)
    big = ICRConfig(iterations=5, step_size=10.0, online_iterations=3)  # a huge step would overshoot without clipping
    actor = PlanRecorder(make_planner(name, task, eps, seed=1, icr=big, cem=FAST_CEM))
    results = run_batch(actor, task, eps, episode_seeds(range(len(eps))))
    actions = np.stack(actor.actions)
    assert actions.shape == (task.horizon, len(eps), 2)
    assert np.all(np.isfinite(actions)) and np.abs(actions).max() <= 1.0
    assert all(np.isfinite(r.reward) for r in results)
    scale = task.action_scale
    for k, plan in enumerate(actor.plans):
        if plan is None:  # greedy and random return their actions unclipped: checked above
            continue
        assert np.abs(plan).max() <= scale + 1e-12
        # The executed action is the planned control, unchanged by the final clip.
        step = 0 if name == "icr-online" else k
        np.testing.assert_allclose(actions[k] * scale, plan[:, step], rtol=0, atol=1e-12)
    if name in ("greedy", "random"):
        assert all(plan is None for plan in actor.plans)
    else:
        assert all(plan is not None for plan in actor.plans)


@pytest.mark.parametrize("name", ["icr", "icr-online", "oracle", "random"])
def test_seeded_planners_are_reproducible(name):
    task, eps = _episodes()
    seeds = episode_seeds(range(len(eps)))

    def actions(seed):
        actor = Recorder(make_planner(name, task, eps, seed=seed, icr=FAST_ICR, cem=FAST_CEM))
        run_batch(actor, task, eps, seeds)
        return np.stack(actor.actions)

    first = actions(5)
    assert np.array_equal(first, actions(5))
    assert not np.array_equal(first, actions(6))


def test_open_loop_planner_replans_for_the_next_episode():
    task, eps = _episodes(count=2)
    planner = ICRPlanner(task, FAST_ICR, seed=0)
    seeds = episode_seeds(range(2))
    run_batch(planner, task, eps, seeds)
    first_plan = planner._plan.copy()
    run_batch(planner, task, eps, seeds)
    assert not np.array_equal(first_plan, planner._plan)  # a fresh random start, not a replay


def test_oracle_beats_a_hand_written_trajectory():
    """Two landmarks on a line: visiting each in turn is good; the oracle does at least as well."""
    task = TaskConfig.preset(2, horizon=4, bound=6.0)
    eps = [{"landmarks": [[3.0, 0.0], [9.0, 0.0]], "agent": [0.0, 0.0]}]
    seeds = episode_seeds([0])
    hand = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])  # to (3,0), stay, on to (9,0)
    hand_reward = run_batch(Replay(hand), task, eps, seeds)[0].reward
    oracle = OraclePlanner.for_episodes(task, eps, CEMConfig(samples=200, iterations=20, populations=2), seed=0)
    oracle_reward = run_batch(oracle, task, eps, seeds)[0].reward
    assert hand_reward > 5.0
    assert oracle_reward >= hand_reward


def test_cem_finds_the_known_optimum_of_one_landmark():
    """One landmark one step away: the best plan sits on it for the whole horizon."""
    sensor, bound = SensorConfig(), 3.0
    agent, points, info = np.zeros((1, 2)), np.array([[[2.0, 1.0]]]), np.full((1, 1, 2), 0.5)
    controls, value = cem_optimize(
        agent, points, info, sensor, 3, bound, CEMConfig(samples=200, iterations=30), np.random.default_rng(0)
    )
    on_top = np.array([[[2.0, 1.0], [0.0, 0.0], [0.0, 0.0]]])
    assert value[0] >= planning_objective(on_top, agent, points, info, sensor)[0] - 1e-3
    assert np.abs(controls).max() <= bound


def test_oracle_needs_one_layout_per_observation():
    task, eps = _episodes(count=3)
    oracle = OraclePlanner.for_episodes(task, eps, FAST_CEM)
    with pytest.raises(ValueError, match="3 episode layouts"):
        run_batch(oracle, task, eps[:2], episode_seeds(range(2)))
    with pytest.raises(ValueError, match=r"\(B, 3, 2\)"):
        OraclePlanner(task, np.zeros((2, 4, 2)))


def test_greedy_heads_for_the_nearest_estimate_when_nothing_is_in_reach():
    task = TaskConfig.preset(1, horizon=3)
    info = np.full((1, 1, 2), 0.5)
    obs = layout.build(np.zeros((1, 2)), info, np.array([[[40.0, -30.0]]]))  # one estimate far away
    action = GreedyPlanner(task)(obs)
    assert np.allclose(action, [[1.0, -0.75]])
    close = layout.build(np.zeros((1, 2)), info, np.array([[[3.0, 0.0]]]))  # reachable: greedy steps onto it
    assert np.allclose(GreedyPlanner(task)(close), [[1.0, 0.0]])


@pytest.mark.parametrize(
    ("factory", "message"),
    [
        (lambda: ICRConfig(iterations=0), "iterations"),
        (lambda: ICRConfig(step_size=-1.0), "step_size"),
        (lambda: CEMConfig(elite_fraction=0.0), "elite_fraction"),
        (lambda: CEMConfig(samples=10, populations=10), "per population"),
        (lambda: CEMConfig(polish_iterations=-1), "polish_iterations"),
        (lambda: GreedyConfig(grid_points=1), "grid_points"),
        (lambda: make_planner("nope", TaskConfig(), []), "unknown planner"),
    ],
)
def test_bad_settings_are_rejected(factory, message):
    with pytest.raises(ValueError, match=message):
        factory()
