"""Baselines of the joint exploration task: frontier exploration, one-step joint greedy, random.

Beside them, two reference planners that are not baselines of the issue's table, to
measure what planning gains over the one-step greedy rule: a receding-horizon
cross-entropy search over short action sequences on the predicted joint reward
(``"receding-cem"``, :class:`RecedingHorizonCEM`), and an open-loop plan of the whole
episode by gradient ascent through the soft FoV (``"joint-gradient-plan"``,
:class:`GradientPlanner`, the landmark task's iCR applied to the joint reward).

The names differ from the landmark task's planners (:data:`policies.planners.PLANNERS`)
wherever the algorithms do; ``random`` is one rule in both tasks
(:class:`policies.planners.RandomPolicy`). The short names ``greedy``, ``icr`` and ``cem``
are refused with the exploration method's name (:data:`AMBIGUOUS_NAMES`).

Each baseline is an *env actor*: called with the batched
:class:`sim.exploration_env.ExplorationVecEnv` between steps, it returns the actions
(B, 2) in [−1, 1]² of all its environments. The frontier baseline reads the estimated
map (what the robot knows, never the true one); the greedy one reads the beliefs. A
trained PPO model is wrapped the same way by :func:`model_env_actor`. Choices:
docs/EXPLORATION.md.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from scipy import ndimage

from policies.planners import RandomPolicy, planning_objective_torch
from sim.config import check_non_negative, check_non_negative_int, check_number, check_positive, check_positive_int
from sim.dynamics import move
from sim.exploration import estimate_occupancy, map_log_det_gain, tile_visibility
from sim.exploration_env import ExplorationConfig, ExplorationVecEnv, JointState, joint_observation, weighted_terms
from sim.fov import soft_visibility
from sim.fov_torch import soft_visibility_torch
from sim.information import information_update, log_det_gain

EnvActor = Callable[[ExplorationVecEnv], np.ndarray]
"""A batched decision rule over the joint environment's state: venv -> actions (B, 2)."""

BASELINES: tuple[str, ...] = ("frontier", "joint-greedy", "random")
"""Names of the baselines, as used in results files and ``--methods`` (the default methods)."""

REFERENCES: tuple[str, ...] = ("receding-cem", "joint-gradient-plan")
"""Reference planners, slower than the baselines, run on request only (``--methods``)."""

METHODS: tuple[str, ...] = BASELINES + REFERENCES
"""Every exploration method :func:`make_baseline` builds."""

AMBIGUOUS_NAMES: dict[str, str] = {"greedy": "joint-greedy", "icr": "joint-gradient-plan", "cem": "receding-cem"}
"""Names of other algorithms in the landmark task (its ``greedy``, ``icr``, its oracle's ``cem``) →
the exploration method they would stand for, named when one is refused (:func:`check_method`)."""


def toward(agent: np.ndarray, target: np.ndarray, action_scale: float) -> np.ndarray:
    """Full-speed actions (B, 2) from ``agent`` toward ``target`` (B, 2); zero where they coincide.

    Full speed along the direction, the larger component at ±1 (an aerial robot flies
    straight, over obstacles).
    """
    d = (target - agent) / action_scale
    peak = np.abs(d).max(axis=-1, keepdims=True)
    return np.where(peak > 1e-12, d / np.maximum(peak, 1e-12), 0.0)


# -- frontier exploration -------------------------------------------------------------------
def frontier_cells(estimate: np.ndarray, min_size: int = 2) -> np.ndarray:
    """Yamauchi's frontier of one estimated map (H, W): known free tiles beside unknown ones.

    A tile is a frontier tile when it is known free (estimate −1) and one of its four
    neighbours is unknown (estimate 0). Frontier tiles are grouped into regions
    (8-connected, :func:`scipy.ndimage.label`); regions of fewer than ``min_size``
    tiles are dropped as noise.

    Returns:
        bool (H, W) of the kept frontier tiles.

    """
    unknown = estimate == 0
    free = estimate == -1
    beside = np.zeros_like(unknown)
    beside[1:, :] |= unknown[:-1, :]
    beside[:-1, :] |= unknown[1:, :]
    beside[:, 1:] |= unknown[:, :-1]
    beside[:, :-1] |= unknown[:, 1:]
    frontier = free & beside
    labels, count = ndimage.label(frontier, structure=np.ones((3, 3), dtype=bool))
    if count == 0:
        return frontier
    sizes = ndimage.sum_labels(frontier, labels, index=np.arange(1, count + 1))
    keep = np.concatenate([[False], sizes >= min_size])
    return keep[labels]


@dataclass(frozen=True)
class FrontierConfig:
    """Frontier exploration settings.

    Attributes:
        min_size: Smallest frontier region kept, tiles.

    """

    min_size: int = 2

    def __post_init__(self) -> None:
        check_positive_int("min_size", self.min_size)


class FrontierExplorer:
    """Nearest-frontier exploration (Yamauchi 1997) on the estimated map.

    At each step: the frontier of the thresholded estimate (:func:`frontier_cells`), the
    frontier tile nearest to the agent (straight-line distance: the robot flies over
    obstacles, so no path search through free space is needed), and a full-speed move
    toward it, which carries the FoV over the frontier into unknown tiles. With no
    frontier (nothing measured yet, at the start), it heads for the nearest unknown
    tile outside the hard FoV; with the whole map known, it stays.
    """

    def __init__(self, config: FrontierConfig | None = None) -> None:
        self.config = config or FrontierConfig()

    def targets(self, venv: ExplorationVecEnv) -> np.ndarray:
        """Target points (B, 2) of every environment (the agent itself where none is left)."""
        cfg, centres = venv.config, venv.centres
        estimate = estimate_occupancy(venv.state.map_mean, venv.state.count)
        shape = cfg.map.shape
        out = venv.state.agent.copy()
        for i in range(venv.num_envs):
            agent = venv.state.agent[i]
            dist = np.linalg.norm(centres - agent, axis=-1)
            frontier = frontier_cells(estimate[i].reshape(shape), self.config.min_size).ravel()
            if not frontier.any():
                frontier = (estimate[i] == 0) & (dist > cfg.sensor.fov_size)
            if frontier.any():
                out[i] = centres[np.flatnonzero(frontier)[dist[frontier].argmin()]]
        return out

    def __call__(self, venv: ExplorationVecEnv) -> np.ndarray:
        return toward(venv.state.agent, self.targets(venv), venv.config.action_scale)


# -- one-step greedy on the joint reward ------------------------------------------------------
@dataclass(frozen=True)
class JointGreedyConfig:
    """Settings of the one-step greedy baseline.

    Attributes:
        grid_points: Candidate actions per axis (a grid over [−1, 1]²).
        min_gain: Below this best predicted reward, head for the nearest landmark estimate.

    """

    grid_points: int = 9
    min_gain: float = 1e-3

    def __post_init__(self) -> None:
        check_positive_int("grid_points", self.grid_points)
        check_non_negative("min_gain", self.min_gain)


def predicted_move(
    agent: np.ndarray,
    info: np.ndarray,
    map_info: np.ndarray,
    mean: np.ndarray,
    action: np.ndarray,
    centres: np.ndarray,
    config: ExplorationConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One predicted step: the new position and the soft information of the landmarks and tiles.

    The environment's soft updates (landmarks at the estimates ``mean``, which broadcast
    against ``agent``'s leading dimensions), without the measurements' effect on the
    estimates, unknown before the step. Returns ``(agent', info', map_info')``.
    """
    agent = move(agent, action, config.action_scale, 0.0)
    sensor = config.sensor
    info = information_update(info, soft_visibility(agent, mean, sensor), sensor.measurement_info)
    return agent, info, map_info + tile_visibility(agent, centres, sensor) * config.map.measurement_info


def belief_plan_rewards(
    state: JointState, centres: np.ndarray, config: ExplorationConfig, plans: np.ndarray
) -> np.ndarray:
    """Predicted joint reward (B, C) of each action sequence ``plans`` (B, C, T, 2) from the beliefs ``state``.

    :func:`predicted_move` step after step along each sequence, summed over its T steps.
    """
    s = state
    plans = np.asarray(plans, dtype=float)
    shape = plans.shape[:2]
    agent = np.broadcast_to(s.agent[:, None], (*shape, 2))
    info = np.broadcast_to(s.info[:, None], (*shape, *s.info.shape[1:]))
    map_info = np.broadcast_to(s.map_info[:, None], (*shape, s.map_info.shape[-1]))
    total = np.zeros(shape)
    for k in range(plans.shape[2]):
        agent, updated, mapped = predicted_move(agent, info, map_info, s.mean[:, None], plans[:, :, k], centres, config)
        land, tiles = weighted_terms(
            log_det_gain(info, updated).sum(axis=-1), map_log_det_gain(map_info, mapped), config
        )
        total += land + tiles
        info, map_info = updated, mapped
    return total


def predicted_plan_rewards(venv: ExplorationVecEnv, plans: np.ndarray) -> np.ndarray:
    """:func:`belief_plan_rewards` from the environments' current beliefs: plans (B, C, T, 2) -> (B, C)."""
    return belief_plan_rewards(venv.state, venv.centres, venv.config, plans)


def candidate_rewards(
    state: JointState, centres: np.ndarray, config: ExplorationConfig, candidates: np.ndarray
) -> np.ndarray:
    """Predicted one-step joint reward (B, C) of each candidate action (C, 2): plans of one step."""
    b = state.agent.shape[0]
    plans = np.broadcast_to(np.asarray(candidates, dtype=float)[None, :, None], (b, len(candidates), 1, 2))
    return belief_plan_rewards(state, centres, config, plans)


def predicted_rewards(venv: ExplorationVecEnv, candidates: np.ndarray) -> np.ndarray:
    """:func:`candidate_rewards` from the environments' current beliefs."""
    return candidate_rewards(venv.state, venv.centres, venv.config, candidates)


class JointGreedy:
    """The grid action with the largest predicted one-step joint reward.

    Where no candidate reaches ``min_gain`` (everything near is known), it moves at
    full speed toward the nearest landmark estimate.
    """

    def __init__(self, config: JointGreedyConfig | None = None) -> None:
        self.config = config or JointGreedyConfig()
        axis = np.linspace(-1.0, 1.0, self.config.grid_points)
        self.candidates = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)

    def act(self, state: JointState, centres: np.ndarray, config: ExplorationConfig) -> np.ndarray:
        """Greedy's actions (B, 2) on the beliefs ``state`` (the environments' or predicted ones)."""
        gains = candidate_rewards(state, centres, config, self.candidates)
        best = self.candidates[gains.argmax(axis=1)]
        agent, mean = state.agent, state.mean
        offsets = mean - agent[:, None]
        nearest = mean[np.arange(len(agent)), np.linalg.norm(offsets, axis=-1).argmin(axis=1)]
        stuck = gains.max(axis=1) < self.config.min_gain
        return np.where(stuck[:, None], toward(agent, nearest, config.action_scale), best)

    def __call__(self, venv: ExplorationVecEnv) -> np.ndarray:
        return self.act(venv.state, venv.centres, venv.config)


# -- receding-horizon cross-entropy planning (a reference) ------------------------------------
@dataclass(frozen=True)
class RecedingHorizonConfig:
    """Settings of the receding-horizon cross-entropy planner (docs/EXPLORATION.md, *Baselines*).

    Attributes:
        plan_steps: Steps each plan looks ahead (fewer near the episode's end).
        samples: Action sequences drawn per environment and iteration.
        iterations: Cross-entropy iterations per decision.
        elite_fraction: Share of the samples, the best, that set the next distribution.
        min_std: Floor of the sampling standard deviation, in units of the normalized action.
        seed: Seed of the sampling generator.

    """

    plan_steps: int = 3
    samples: int = 256
    iterations: int = 5
    elite_fraction: float = 0.1
    min_std: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        check_positive_int("plan_steps", self.plan_steps)
        check_positive_int("samples", self.samples)
        check_positive_int("iterations", self.iterations)
        check_number(
            "elite_fraction", self.elite_fraction, low=0.0, high=1.0, low_open=True, allowed="a number in (0, 1]"
        )
        check_non_negative("min_std", self.min_std)
        check_non_negative_int("seed", self.seed)


class RecedingHorizonCEM:
    """Receding-horizon cross-entropy search on :func:`predicted_plan_rewards`.

    Each step it searches ``plan_steps``-step action sequences, flies the first action
    of the best one found, and searches again at the next step. The first sample of the
    first iteration is the greedy baseline's action held for the whole plan, so the
    search never starts below the one-step rule's choice.
    """

    def __init__(self, config: RecedingHorizonConfig | None = None) -> None:
        self.config = config or RecedingHorizonConfig()
        self.rng = np.random.default_rng(self.config.seed)
        self.greedy = JointGreedy()

    def plan(self, venv: ExplorationVecEnv) -> tuple[np.ndarray, np.ndarray]:
        """The best sequences found (B, T, 2) and their predicted joint rewards (B,)."""
        cfg = self.config
        b, rows = venv.num_envs, np.arange(venv.num_envs)
        steps = int(max(1, min(cfg.plan_steps, venv.config.horizon - int(venv.t.min()))))
        n_elite = max(1, round(cfg.elite_fraction * cfg.samples))
        mean, std = np.zeros((b, steps, 2)), np.ones((b, steps, 2))
        best, best_value = np.zeros((b, steps, 2)), np.full(b, -np.inf)
        start = self.greedy(venv)
        for i in range(cfg.iterations):
            plans = mean[:, None] + std[:, None] * self.rng.standard_normal((b, cfg.samples, steps, 2))
            plans = np.clip(plans, -1.0, 1.0)
            if i == 0:
                plans[:, 0] = start[:, None]
            values = predicted_plan_rewards(venv, plans)
            order = np.argsort(-values, axis=1)[:, :n_elite]
            elite = np.take_along_axis(plans, order[:, :, None, None], axis=1)
            mean, std = elite.mean(axis=1), np.maximum(elite.std(axis=1), cfg.min_std)
            top = values[rows, order[:, 0]]
            better = top > best_value
            best[better], best_value[better] = elite[better, 0], top[better]
        return best, best_value

    def __call__(self, venv: ExplorationVecEnv) -> np.ndarray:
        return self.plan(venv)[0][:, 0]


# -- open-loop gradient planning of the whole episode (a reference) -----------------------------
def joint_plan_objective_torch(
    controls: torch.Tensor,
    state: JointState,
    centres: np.ndarray,
    config: ExplorationConfig,
) -> torch.Tensor:
    """:func:`predicted_plan_rewards` in torch for autograd: plans (B, C, T, 2) -> (B, C).

    The information only adds up along a plan, so the chained one-step gains telescope
    into the log-ratio of the final to the initial information: the landmark term is the
    landmark task's :func:`policies.planners.planning_objective_torch` at the estimates,
    the map term the same sum over the tiles.
    """
    t = functools.partial(torch.as_tensor, dtype=controls.dtype)
    agent, info, map_info = t(state.agent)[:, None], t(state.info)[:, None], t(state.map_info)[:, None]
    steps = config.action_scale * controls.clamp(-1.0, 1.0)
    r_land = planning_objective_torch(steps, agent, t(state.mean)[:, None], info, config.sensor)
    xi = soft_visibility_torch(agent[..., None, :] + torch.cumsum(steps, dim=-2), t(centres), config.sensor)
    r_map = torch.log1p(xi.sum(dim=-2) * config.map.measurement_info / map_info).sum(dim=-1)
    land, mapped = weighted_terms(r_land, r_map, config)
    return land + mapped


@dataclass(frozen=True)
class GradientPlanConfig:
    """Settings of the open-loop gradient planner (docs/EXPLORATION.md, *Baselines*).

    Attributes:
        starts: Plans optimized side by side per episode: greedy's predicted flight
            and ``starts − 1`` uniform random sequences.
        iterations: Adam steps on the plans.
        step: Adam step size, in units of the normalized action.
        seed: Seed of the random starts.

    """

    starts: int = 8
    iterations: int = 200
    step: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        check_positive_int("starts", self.starts)
        check_non_negative_int("iterations", self.iterations)
        check_positive("step", self.step)
        check_non_negative_int("seed", self.seed)


class GradientPlanner:
    """Open-loop planning of the whole episode by gradient ascent through the soft FoV.

    At the episode's first step it runs Adam on :func:`joint_plan_objective_torch` from
    several starts (projected to [−1, 1]²) and then flies the best plan open loop. One
    start is the greedy rule flown on the predicted beliefs (no measurements, so it knows
    nothing the robot does not), and a start is kept where Adam ends below it, so the plan
    is never predicted below greedy's. All environments must start their episodes
    together (as in an evaluation).
    """

    def __init__(self, config: GradientPlanConfig | None = None) -> None:
        self.config = config or GradientPlanConfig()
        self.rng = np.random.default_rng(self.config.seed)
        self.greedy = JointGreedy()
        self.plans: np.ndarray | None = None

    def greedy_flight(self, venv: ExplorationVecEnv) -> np.ndarray:
        """Greedy's actions (B, H, 2) on the beliefs predicted along its own flight."""
        cfg, belief = venv.config, venv.state
        actions = []
        for _ in range(cfg.horizon):
            a = self.greedy.act(belief, venv.centres, cfg)
            agent, info, map_info = predicted_move(
                belief.agent, belief.info, belief.map_info, belief.mean, a, venv.centres, cfg
            )
            belief = replace(belief, agent=agent, info=info, map_info=map_info)
            actions.append(a)
        return np.stack(actions, axis=1)

    def plan(self, venv: ExplorationVecEnv) -> tuple[np.ndarray, np.ndarray]:
        """The best plans (B, H, 2) from the current state and their predicted joint rewards (B,)."""
        cfg, b = self.config, venv.num_envs
        starts = self.rng.uniform(-1.0, 1.0, size=(b, cfg.starts, venv.config.horizon, 2))
        starts[:, 0] = self.greedy_flight(venv)
        controls = torch.tensor(starts, dtype=torch.float64, requires_grad=True)
        with torch.no_grad():
            first = joint_plan_objective_torch(controls, venv.state, venv.centres, venv.config).numpy()
        optimizer = torch.optim.Adam([controls], lr=cfg.step)
        for _ in range(cfg.iterations):
            optimizer.zero_grad()
            (-joint_plan_objective_torch(controls, venv.state, venv.centres, venv.config).sum()).backward()
            optimizer.step()
            with torch.no_grad():
                controls.clamp_(-1.0, 1.0)
        with torch.no_grad():
            value = joint_plan_objective_torch(controls, venv.state, venv.centres, venv.config).numpy()
        # Adam need not climb every start, so a start is kept where its last plan fell below it.
        plans = np.where((value >= first)[..., None, None], controls.detach().numpy(), starts)
        value = np.maximum(value, first)
        rows, best = np.arange(b), value.argmax(axis=1)
        return plans[rows, best], value[rows, best]

    def __call__(self, venv: ExplorationVecEnv) -> np.ndarray:
        t = venv.t
        if np.all(t == 0):
            self.plans = self.plan(venv)[0]
        elif self.plans is None or np.any(t != t[0]):
            raise ValueError("the gradient planner plans whole episodes: all environments must start together")
        return self.plans[:, int(t[0])]


def random_env_actor(seed: int = 0) -> EnvActor:
    """The landmark task's :class:`policies.planners.RandomPolicy` as an :data:`EnvActor`: one draw per environment."""
    policy = RandomPolicy(seed)
    return lambda venv: policy.actions(venv.num_envs)


def model_env_actor(model: Any, deterministic: bool = True) -> EnvActor:
    """Wrap an SB3 model of the joint network as an :data:`EnvActor`.

    The observation is built with the keys the model was trained on: a model with the
    time input gets ``"time"`` whatever the environment's ``time_input``, one without
    it never does, so models of both kinds run side by side on one environment.
    """
    with_time = "time" in getattr(model.observation_space, "spaces", {})

    def act(venv: ExplorationVecEnv) -> np.ndarray:
        config = replace(venv.config, time_input=with_time)
        return model.predict(joint_observation(venv.state, config, venv.t), deterministic=deterministic)[0]

    return act


def check_method(name: str) -> str:
    """``name`` if it is an exploration method (:data:`METHODS`).

    Raises:
        ValueError: Naming the exploration method for a name of :data:`AMBIGUOUS_NAMES`, or
            the known methods for another name.

    """
    if name in METHODS:
        return name
    if name in AMBIGUOUS_NAMES:
        raise ValueError(
            f"{name!r} is ambiguous beside the landmark task's planners; "
            f"the exploration method is {AMBIGUOUS_NAMES[name]!r}"
        )
    raise ValueError(f"unknown exploration method {name!r}; choose from {', '.join(METHODS)}")


def make_baseline(name: str, seed: int = 0) -> EnvActor:
    """The baseline or reference planner ``name`` (one of :data:`METHODS`).

    Raises:
        ValueError: For another name (:func:`check_method`).

    """
    name = check_method(name)
    if name == "frontier":
        return FrontierExplorer()
    if name == "joint-greedy":
        return JointGreedy()
    if name == "random":
        return random_env_actor(seed)
    if name == "receding-cem":
        return RecedingHorizonCEM(RecedingHorizonConfig(seed=seed))
    return GradientPlanner(GradientPlanConfig(seed=seed))
