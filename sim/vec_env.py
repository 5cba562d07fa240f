"""A native batched SB3 ``VecEnv`` of ``LandmarkLocalization2D-v0``.

All environments step together as arrays through the same pure functions of the task
core (:mod:`sim.landmark_task`) and the same sensor model object as the single
environment; only resets loop over environments (once an episode, to draw
its randomness from that environment's own generator). With the same seeds it
produces exactly the trajectories of N ``LandmarkLocalization2DEnv`` copies in a
``DummyVecEnv``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sim import observation as obs_layout
from sim.array_vec_env import ArrayVecEnv, batchable_env
from sim.config import TaskConfig, check_positive_int
from sim.dynamics import check_actions, parse_reset_options
from sim.landmark_env import LandmarkLocalization2DEnv
from sim.landmark_task import (
    Belief,
    make_task,
    mean_absolute_error,
    move_robot,
    observation_space,
    sense,
    start_episode,
    step_draws,
    update_belief,
)
from sim.sensor_model import SensorModel, make_sensor_model

__all__ = ["COUNT_SAMPLINGS", "ArrayVecEnv", "LandmarkVecEnv", "check_actions", "count_probabilities"]

COUNT_SAMPLINGS = ("episode", "step")
"""How mixed-count training draws each episode's landmark count (docs/METHOD.md §5):
``"episode"``: uniformly over the counts (each count gets the same share of episodes);
``"step"``: with probability proportional to 1 / the count's horizon (each count gets
the same expected share of environment steps)."""


def count_probabilities(horizons: Sequence[int], sampling: str) -> np.ndarray:
    """The probability of drawing each count for an episode, from the counts' horizons.

    Args:
        horizons: Each count's episode horizon (steps), in the order of the counts.
        sampling: One of :data:`COUNT_SAMPLINGS`.

    Returns:
        Probabilities (K,) summing to 1: uniform for ``"episode"``, proportional
        to ``1 / horizon`` for ``"step"`` (so that ``p * horizon`` is uniform).

    Raises:
        ValueError: For an unknown ``sampling`` or a horizon that is not positive.

    """
    if sampling not in COUNT_SAMPLINGS:
        raise ValueError(f"count_sampling must be one of {COUNT_SAMPLINGS}, got {sampling!r}")
    h = np.asarray(horizons, dtype=float)
    if h.ndim != 1 or h.size == 0 or np.any(h <= 0):
        raise ValueError(f"horizons must be positive, got {list(horizons)}")
    weights = np.ones_like(h) if sampling == "episode" else 1.0 / h
    return weights / weights.sum()


class LandmarkVecEnv(ArrayVecEnv):
    """N landmark localization environments stepped as one batch.

    Spaces, reward and sensor are those of
    :class:`~sim.landmark_env.LandmarkLocalization2DEnv` (see its tables); with
    mixed counts the observation is padded to the largest count (information 0
    and mean 0 in the padding slots).

    Args:
        num_envs: Number of environments.
        task: Task configuration; if None, built from ``task_settings`` like the
            gymnasium environment's keyword arguments.
        auto_reset: Reset an environment as soon as its episode ends (SB3's convention).
        landmark_counts: Landmark counts to draw each episode's count from (padded
            to the largest, with each count's preset horizon and bound); None: the
            task's count only.
        count_sampling: How an episode's count is drawn from ``landmark_counts``,
            one of :data:`COUNT_SAMPLINGS` (``"episode"``: uniformly; ``"step"``:
            each count gets the same expected share of steps).
        sensor_model: The sensor model, as the gymnasium environment's
            ``sensor_model`` (default: the paper's analytic sensor); a
            :class:`~sim.sensor_model.SensorModel` given here is the object every
            step senses with.
        **task_settings: Task keywords of :func:`sim.landmark_task.make_task`
            (:data:`~sim.landmark_task.TASK_KEYWORDS`: ``n_landmarks``, ``horizon``,
            ``bound``, ``fov_shape``, ...).

    ## Info (per environment and step)

    | Key                    | Type       | Meaning                                                  |
    |------------------------|------------|----------------------------------------------------------|
    | ``sensed_gain``        | float (n,) | per-landmark gain of Yₛ of that episode's real landmarks |
    | ``sensed_reward``      | float      | their sum                                                |
    | ``sensed_return``      | float      | its sum over the episode so far                          |
    | ``sensed_info_return`` | float      | the I / V information's gain so far                      |
    | ``terminal_observation`` | float32 (2 + 4n,) | last step only: the episode's last observation  |
    | ``TimeLimit.truncated`` | bool      | last step only: False (episodes terminate)               |
    | ``mae``                | float      | last step only: the episode's final MAE, m               |

    """

    def __init__(
        self,
        num_envs: int,
        task: TaskConfig | None = None,
        auto_reset: bool = True,
        landmark_counts: Sequence[int] | None = None,
        count_sampling: str = "episode",
        sensor_model: str | SensorModel | None = None,
        **task_settings: Any,
    ) -> None:
        num_envs = check_positive_int("num_envs", num_envs)
        if task is not None and not isinstance(task, TaskConfig):
            raise ValueError(f"task must be a TaskConfig, got {type(task).__name__}")
        if task is not None and task_settings:
            raise TypeError(f"give a task or task keywords, not both (got task and {sorted(task_settings)})")
        self.task = task or make_task(**task_settings)
        self.sensor_model = make_sensor_model(sensor_model, self.task.sensor)
        self.tasks = self._count_tasks(self.task, landmark_counts)
        self.mixed = len(self.tasks) > 1
        self.count_sampling = count_sampling
        self.count_probs = count_probabilities([t.horizon for t in self.tasks.values()], count_sampling)
        padded = max(self.tasks.values(), key=lambda t: t.n_landmarks)
        padded = replace(padded, horizon=max(t.horizon for t in self.tasks.values()))
        action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        super().__init__(num_envs, observation_space(padded), action_space, auto_reset)
        n, h, b = padded.n_landmarks, padded.horizon, num_envs
        self.mask = np.ones((b, n), dtype=bool)
        self.horizon = np.full(b, self.task.horizon, dtype=np.int64)
        self.landmarks = np.zeros((b, n, 2))
        self.agent = np.zeros((b, 2))
        self.mean = np.zeros((b, n, 2))
        self.information = np.ones((b, n, 2))
        self.sensed_info = np.ones((b, n, 2))
        self.sensed_return = np.zeros(b)
        self.measured_info = np.ones((b, n, 2))
        self.measured_info_return = np.zeros(b)
        self.pose_error = np.zeros((b, 6))
        self.draws = {k: np.zeros((b, *shape)) for k, shape in self.sensor_model.draw_shapes(h, n).items()}
        self.meas_noise = np.zeros((b, h, n, 2))
        self.motion_noise = np.zeros((b, h, 2))
        self.t = np.zeros(b, dtype=np.int64)

    @classmethod
    def like(cls, env: LandmarkLocalization2DEnv, num_envs: int, **options: Any) -> LandmarkVecEnv:
        """A batch of ``env``'s task sensed by ``env``'s own sensor model object (for training on what it senses).

        Args:
            env: A gymnasium environment of the task (unwrapped or not).
            num_envs: Number of environments.
            **options: Further arguments of the constructor (``auto_reset``,
                ``landmark_counts``, ``count_sampling``).

        Raises:
            ValueError: If ``env`` senses through its own ``_sense`` (a rendered
                sensor, as the MuJoCo environment's) rather than its sensor model:
                that hook steps one environment and cannot run batched.

        """
        env = batchable_env(env, LandmarkLocalization2DEnv, "_sense", "a sim.sensor_model.SensorModel")
        return cls(num_envs, task=env.task, sensor_model=env.sensor_model, **options)

    @staticmethod
    def _count_tasks(task: TaskConfig, counts: Sequence[int] | None) -> dict[int, TaskConfig]:
        if not counts:
            return {task.n_landmarks: task}
        counts = sorted({check_positive_int("landmark_counts", c) for c in counts})
        return {c: task.for_landmark_count(c) for c in counts}

    # -- resets -------------------------------------------------------------------
    def _start_env(self, i: int, rng: np.random.Generator, options: dict[str, Any]) -> None:
        if self.mixed:
            if options:
                raise ValueError("reset options need a fixed landmark count (no landmark_counts)")
            # "episode" draws with integers(): the draws the committed mixed-count models trained on.
            if self.count_sampling == "episode":
                pick = rng.integers(len(self.tasks))
            else:
                pick = rng.choice(len(self.tasks), p=self.count_probs)
            task = self.tasks[list(self.tasks)[pick]]
        else:
            task = self.task
        n, h = task.n_landmarks, task.horizon
        start = start_episode(rng, task, self.sensor_model, parse_reset_options(options, task))
        ep = start.episode
        for array in (self.landmarks, self.mean, self.information, self.sensed_info, self.measured_info,
                      self.meas_noise, self.motion_noise, *self.draws.values()):  # fmt: skip
            array[i] = 0.0
        for name, values in start.draws.items():
            self.draws[name][i][tuple(slice(0, s) for s in values.shape)] = values
        self.pose_error[i] = start.pose_error
        self.landmarks[i, :n], self.agent[i], self.mean[i, :n], self.information[i, :n] = (
            ep.landmarks,
            ep.agent,
            ep.mean,
            ep.info,
        )
        self.sensed_info[i, :n] = ep.info
        self.sensed_return[i] = 0.0
        self.measured_info[i, :n] = ep.info
        self.measured_info_return[i] = 0.0
        self.meas_noise[i, :h, :n], self.motion_noise[i, :h] = ep.meas_noise, ep.motion_noise
        self.mask[i] = np.arange(self.mask.shape[1]) < n
        self.horizon[i] = h
        self.t[i] = 0

    # -- stepping -------------------------------------------------------------------
    def _step(self, actions: np.ndarray) -> VecEnvStepReturn:
        task, rows, k = self.task, self._rows, self.t
        mask = self.mask if self.mixed else None
        pose_draw = self.draws["pose"][rows, k + 1] if "pose" in self.draws else None
        self.agent, self.pose_error = move_robot(self.agent, self.pose_error, actions, self.motion_noise[rows, k],
                                                 pose_draw, task.action_scale, self.sensor_model.pose)  # fmt: skip
        reading = sense(self.sensor_model, self.agent, self.landmarks, self.meas_noise[rows, k],
                        step_draws(self.draws, (rows, k)), self.pose_error)  # fmt: skip
        belief = Belief(self.mean, self.information, self.sensed_info, self.measured_info)
        out = update_belief(belief, reading, self.estimated_agent, task.sensor, mask, task.sensed_info_weight)
        self.mean, self.information = out.belief.mean, out.belief.info
        self.sensed_info, self.measured_info = out.belief.sensed_info, out.belief.measured_info
        self.sensed_return += out.sensed_reward
        self.measured_info_return += out.measured_reward
        self.t += 1
        rewards = out.reward.astype(np.float32)
        dones = self.t >= self.horizon
        counts = self.mask.sum(axis=1)
        infos: list[dict[str, Any]] = [
            {
                "sensed_gain": out.sensed_gains[i, : counts[i]].copy(),
                "sensed_reward": float(out.sensed_reward[i]),
                "sensed_return": float(self.sensed_return[i]),
                "sensed_info_return": float(self.measured_info_return[i]),
            }
            for i in range(self.num_envs)
        ]

        def summary(ended: np.ndarray) -> list[dict[str, Any]]:
            # Padding slots hold 0 for both truth and estimate, so rescale to the real coordinates.
            mae = mean_absolute_error(self.landmarks, self.mean) * self.mask.shape[1] / counts
            return [{"mae": float(mae[i])} for i in ended]

        obs = self._end_episodes(dones, self._obs(), infos, summary)
        return obs, rewards, dones, infos

    @property
    def estimated_agent(self) -> np.ndarray:
        """Where each robot believes it is (num_envs, 2): the truth plus its navigation error's planar part."""
        return self.agent + self.pose_error[:, :2]

    def _obs(self) -> np.ndarray:
        return obs_layout.build(self.estimated_agent, self.information, self.mean)
