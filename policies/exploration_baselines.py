"""Baselines of the joint exploration task: frontier exploration, one-step greedy, random.

Each baseline is an *env actor*: called with the batched
:class:`sim.exploration_env.ExplorationVecEnv` between steps, it returns the actions
(B, 2) in [−1, 1]² of all its environments. The frontier baseline reads the estimated
map (what the robot knows, never the true one); the greedy one reads the beliefs. A
trained PPO model is wrapped the same way by :func:`model_env_actor`. Choices:
docs/EXPLORATION.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import ndimage

from sim.config import check_non_negative, check_positive_int
from sim.exploration import estimate_occupancy, map_log_det_gain, tile_visibility
from sim.exploration_env import ExplorationVecEnv, joint_observation, weighted_terms
from sim.fov import soft_visibility
from sim.information import information_update, log_det_gain

EnvActor = Callable[[ExplorationVecEnv], np.ndarray]
"""A batched decision rule over the joint environment's state: venv -> actions (B, 2)."""

BASELINES: tuple[str, ...] = ("frontier", "greedy", "random")
"""Names of the baselines, as used in results files and ``--methods``."""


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


def predicted_rewards(venv: ExplorationVecEnv, candidates: np.ndarray) -> np.ndarray:
    """Predicted one-step joint reward (B, C) of each candidate action (C, 2).

    The soft information updates of the landmarks (at their current estimates) and of
    the tiles, as the environment computes them, without the measurements' effect on
    the estimates (unknown before the step).
    """
    cfg, s = venv.config, venv.state
    agent = s.agent[:, None, :] + cfg.action_scale * candidates[None]  # (B, C, 2)
    vis = soft_visibility(agent, s.mean[:, None], cfg.sensor)  # (B, C, n)
    info = s.info[:, None]
    r_land = log_det_gain(
        np.broadcast_to(info, (*vis.shape, 2)), information_update(info, vis, cfg.sensor.measurement_info)
    ).sum(axis=-1)
    xi = tile_visibility(agent, venv.centres, cfg.sensor)  # (B, C, n_m)
    before = s.map_info[:, None]
    r_map = map_log_det_gain(np.broadcast_to(before, xi.shape), before + xi * cfg.map.measurement_info)
    land, mapped = weighted_terms(r_land, r_map, cfg)
    return land + mapped


class JointGreedy:
    """The grid action with the largest predicted one-step joint reward.

    Where no candidate reaches ``min_gain`` (everything near is known), it moves at
    full speed toward the nearest landmark estimate.
    """

    def __init__(self, config: JointGreedyConfig | None = None) -> None:
        self.config = config or JointGreedyConfig()
        axis = np.linspace(-1.0, 1.0, self.config.grid_points)
        self.candidates = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)

    def __call__(self, venv: ExplorationVecEnv) -> np.ndarray:
        gains = predicted_rewards(venv, self.candidates)
        best = self.candidates[gains.argmax(axis=1)]
        agent, mean = venv.state.agent, venv.state.mean
        offsets = mean - agent[:, None]
        nearest = mean[np.arange(len(agent)), np.linalg.norm(offsets, axis=-1).argmin(axis=1)]
        stuck = gains.max(axis=1) < self.config.min_gain
        return np.where(stuck[:, None], toward(agent, nearest, venv.config.action_scale), best)


class RandomActor:
    """Uniform random actions in [−1, 1]² from a seeded generator."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, venv: ExplorationVecEnv) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(venv.num_envs, 2))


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


def make_baseline(name: str, seed: int = 0) -> EnvActor:
    """The baseline ``name`` (one of :data:`BASELINES`).

    Raises:
        ValueError: For an unknown name.

    """
    if name == "frontier":
        return FrontierExplorer()
    if name == "greedy":
        return JointGreedy()
    if name == "random":
        return RandomActor(seed)
    raise ValueError(f"unknown baseline {name!r}; choose from {BASELINES}")
