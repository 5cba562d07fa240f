"""Running episodes: actors, the batched 2-D rollout, the single-env rollout, and the protocol.

An :data:`Actor` is a batched decision rule (observations in, actions in [−1, 1]² out);
learned models (:func:`model_actor`) and planners (``policies.planners``) are both
actors. :func:`run_batch` runs fixed episodes side by side in the batched 2-D env;
:func:`run_episode` runs one fixed episode in any gymnasium env of the task (the 2-D
env or the MuJoCo one). Both return :class:`EpisodeResult` s. :func:`evaluate_actors`
is the evaluation protocol of docs/METHOD.md §6 (seed model k runs its share).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO

from policies.episodes import EpisodeSet, episode_seeds, protocol_chunks
from sim.config import TaskConfig
from sim.landmark_env import mean_absolute_error
from sim.observation import landmark_count, pad
from sim.vec_env import LandmarkVecEnv

INFERENCE_THREADS = 1
"""Torch intra-op threads while an evaluation's policies run. A matrix product sums in an
order that depends on the thread count, so the actions, and the results in their 5th or
6th decimal, would depend on the process (the driver has one thread per core, a Ray
worker one); one thread everywhere makes every executor write the same bytes."""


@contextmanager
def inference_threads(threads: int = INFERENCE_THREADS) -> Iterator[None]:
    """Run the block with ``threads`` torch intra-op threads, restoring the previous count after."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@dataclass
class EpisodeResult:
    """Outcome of one test episode.

    Attributes:
        reward: Episode return, log det Y_T − log det Y_0.
        mae: Final mean absolute error of the estimates, metres.
        trajectory: Agent positions (horizon + 1, 2).
        landmarks: True landmarks (n, 2).
        mean: Final estimates (n, 2).
        information: Final information diagonals (n, 2).
        decision_s: Mean wall time of one decision, seconds.
        measurements: (landmark, step) measurements the sensor made, where the env reports them.
        sensed_reward: Sensed return, the log-det gain of what the sensor really measured
            (docs/METHOD.md §4; ``info["sensed_return"]`` at the episode end).
        sensed_info: The same with each detection's own V (I/V a detection;
            ``info["sensed_info_return"]``), where the env reports it.
        measurements_in_fov: The measurements whose true centre lay in the hard FoV.
        false_associations: Measurements made of another landmark's (or the ground's) pixels,
            where the env reports them (MuJoCo).

    """

    reward: float
    mae: float
    trajectory: np.ndarray
    landmarks: np.ndarray
    mean: np.ndarray
    information: np.ndarray
    decision_s: float = 0.0
    measurements: int | None = None
    sensed_reward: float | None = None
    sensed_info: float | None = None
    measurements_in_fov: int | None = None
    false_associations: int | None = None

    def summary(self) -> dict[str, float]:
        """The per-episode record written to results files."""
        record = {"reward": round(self.reward, 6), "mae": round(self.mae, 6)}
        if self.sensed_reward is not None:
            record["sensed_reward"] = round(self.sensed_reward, 6)
        if self.sensed_info is not None:
            record["sensed_info"] = round(self.sensed_info, 6)
        return record


Actor = Callable[[np.ndarray], np.ndarray]
"""A batched decision rule: observations (B, D) -> actions (B, 2) in [−1, 1]."""


def pad_observations(obs: np.ndarray, n_max: int) -> np.ndarray:
    """Pad observations of n landmarks to ``n_max`` slots (see :func:`sim.observation.pad`)."""
    return pad(obs, n_max)


def model_actor(model: PPO, deterministic: bool = True) -> Actor:
    """Wrap an SB3 model as an :data:`Actor`.

    An attention model whose space has more landmark slots than the episodes
    (one trained on a mix of counts) gets its observations padded.
    """
    width = model.observation_space.shape[0]

    def act(obs: np.ndarray) -> np.ndarray:
        if obs.shape[-1] < width:
            obs = pad_observations(obs, landmark_count(width))
        return model.predict(obs, deterministic=deterministic)[0]

    return act


def run_batch(
    actor: Actor,
    task: TaskConfig,
    episodes: Sequence[dict[str, Any]],
    seeds: Sequence[int],
    info: Any = None,
    sensor_model: Any = None,
) -> list[EpisodeResult]:
    """Run fixed episodes side by side in one :class:`LandmarkVecEnv`.

    Args:
        actor: Batched decision rule.
        task: The task (its horizon, FoV, motion noise, ...).
        episodes: Fixed layouts ``{"landmarks", "agent"}``.
        seeds: One seed per episode (initial estimates and noise).
        info: Optional initial information for every episode (scalar, n or n×2).
        sensor_model: The env's sensor model (default: the paper's sensor; :mod:`sim.sensor_model`).

    Returns:
        One :class:`EpisodeResult` per episode, in order.

    """
    if len(seeds) != len(episodes):
        raise ValueError(f"need one seed per episode, got {len(seeds)} seeds for {len(episodes)} episodes")
    venv = LandmarkVecEnv(len(episodes), task=task, auto_reset=False, sensor_model=sensor_model)
    venv._seeds = [int(s) for s in seeds]
    options = [{"landmarks": ep["landmarks"], "agent": ep["agent"]} for ep in episodes]
    if info is not None:
        options = [{**o, "info": info} for o in options]
    venv.set_options(options)
    obs = venv.reset()
    trajectory = [venv.agent.copy()]
    total = np.zeros(len(episodes))
    spent = 0.0
    for _ in range(task.horizon):
        start = time.perf_counter()
        actions = actor(obs)
        spent += time.perf_counter() - start
        obs, rewards, _, _ = venv.step(actions)
        total += rewards
        trajectory.append(venv.agent.copy())
    traj = np.stack(trajectory, axis=1)
    mae = mean_absolute_error(venv.landmarks, venv.mean)
    # The actor decides for the whole batch at once: share its time per episode decision.
    per_decision = spent / (task.horizon * len(episodes))
    return [
        EpisodeResult(
            float(total[i]),
            float(mae[i]),
            traj[i],
            venv.landmarks[i].copy(),
            venv.mean[i].copy(),
            venv.information[i].copy(),
            per_decision,
            sensed_reward=float(venv.sensed_return[i]),
        )
        for i in range(len(episodes))
    ]


def run_episode(actor: Actor, env: Any, episode: dict[str, Any], seed: int) -> EpisodeResult:
    """Run one fixed episode in a single gymnasium env of the task (2-D or MuJoCo).

    The actor gets a batch of one observation, exactly as in :func:`run_batch`. The env
    must expose ``trajectory``, ``landmarks``, ``mean``, ``info`` and ``t`` on its
    unwrapped instance and report ``mae`` (and ``measured``, if it counts
    measurements) in its step info.
    """
    obs, _ = env.reset(seed=seed, options={"landmarks": episode["landmarks"], "agent": episode["agent"]})
    total, measurements, in_fov, wrong, spent = 0.0, 0, 0, 0, 0.0
    terminated = truncated = False
    info: dict = {}
    while not (terminated or truncated):
        start = time.perf_counter()
        action = actor(np.asarray(obs)[None])[0]
        spent += time.perf_counter() - start
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        measurements += int(np.sum(info.get("measured", 0)))
        in_fov += int(np.sum(info.get("measured_in_fov", 0)))
        wrong += int(np.sum(info.get("false_association", 0)))
    base = env.unwrapped
    return EpisodeResult(
        reward=float(total),
        mae=float(info["mae"]),
        trajectory=np.asarray(base.trajectory),
        landmarks=base.landmarks.copy(),
        mean=base.mean.copy(),
        information=base.information.copy(),
        decision_s=spent / max(1, base.t),
        measurements=measurements,
        sensed_reward=float(info["sensed_return"]) if "sensed_return" in info else None,
        sensed_info=float(info["sensed_info_return"]) if "sensed_info_return" in info else None,
        measurements_in_fov=in_fov if "measured_in_fov" in info else None,
        false_associations=wrong if "false_association" in info else None,
    )


def evaluate_actors(
    actors: Sequence[Actor], episode_set: EpisodeSet, task: TaskConfig, info: Any = None
) -> list[EpisodeResult]:
    """Run the protocol: actor i runs its share of the episodes; results in episode order."""
    results: list[EpisodeResult] = []
    for actor, chunk in zip(actors, protocol_chunks(len(episode_set.episodes), len(actors)), strict=True):
        if len(chunk):
            episodes = [episode_set.episodes[i] for i in chunk]
            results.extend(run_batch(actor, task, episodes, episode_seeds(chunk), info=info))
    return results
