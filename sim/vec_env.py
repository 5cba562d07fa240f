"""A native batched SB3 ``VecEnv`` of ``LandmarkLocalization2D-v0``.

All environments step together as arrays through the same pure functions as the
single environment; only resets loop over environments (once an episode, to draw
its randomness from that environment's own generator). With the same seeds it
produces exactly the trajectories of N ``LandmarkLocalization2DEnv`` copies in a
``DummyVecEnv``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from perception.pose import pose_error_advance, pose_error_start
from sim import observation as obs_layout
from sim.config import TaskConfig, check_positive_int
from sim.dynamics import as_numbers, move, parse_reset_options, sample_episode
from sim.information import filter_update, sensed_update
from sim.landmark_env import make_task, mean_absolute_error, observation_space
from sim.sensor_model import SensorModel, make_sensor_model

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


def check_actions(actions: object, num_envs: int) -> np.ndarray:
    """Validate the actions of ``num_envs`` environments: real numbers, finite, ``num_envs`` × 2.

    Strings and booleans are refused as in the single environment
    (:func:`sim.landmark_env.check_action`); a numeric numpy array takes the fast path.

    Raises:
        ValueError: For a non-number, a wrong count or a non-finite entry (naming the environments).

    """
    arr = as_numbers(actions, "actions")
    if arr.size != 2 * num_envs:
        raise ValueError(f"actions must be {num_envs}x2 numbers, got shape {arr.shape}")
    arr = arr.reshape(num_envs, 2)
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1)).tolist()
        raise ValueError(f"actions of environments {bad} are not finite; allowed: numbers in [-1, 1]")
    return arr


class ArrayVecEnv(VecEnv):
    """The plumbing of a batched environment that steps all its environments as arrays.

    Its environments share one configuration, so attributes are read once for all and
    there are no per-environment objects to call or wrap.
    """

    def close(self) -> None:
        """Nothing to release."""

    def _indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"{type(self).__name__} shares one configuration; cannot set {attr_name!r} per env")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kw: Any) -> list[Any]:
        raise AttributeError(f"{type(self).__name__} has no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


class LandmarkVecEnv(ArrayVecEnv):
    """N landmark localization environments stepped as one batch.

    Args:
        num_envs: Number of environments.
        task: Task configuration; if None, built from ``env_kwargs`` like the
            gymnasium environment's keyword arguments.
        auto_reset: Reset an environment as soon as its episode ends (SB3's convention).
        landmark_counts: Landmark counts to draw each episode's count from (padded
            to the largest, with each count's preset horizon and bound); None: the
            task's count only.
        count_sampling: How an episode's count is drawn from ``landmark_counts``,
            one of :data:`COUNT_SAMPLINGS` (``"episode"``: uniformly, the original
            behaviour; ``"step"``: each count gets the same expected share of steps).
        sensor_model: The sensor model, as the gymnasium environment's
            ``sensor_model`` (default: the paper's analytic sensor).
        **env_kwargs: Keyword arguments of :func:`sim.landmark_env.make_task`
            (``n_landmarks``, ``horizon``, ``bound``, ``fov_shape``, ...).

    Each step's per-environment info carries the sensed information keys of the
    gymnasium environment: ``sensed_gain`` (float array (n,) of that episode's
    real landmarks), ``sensed_reward`` and ``sensed_return`` (floats; docs/METHOD.md
    §4); the last step of an episode adds ``terminal_observation``,
    ``TimeLimit.truncated`` (False) and ``mae``.

    """

    render_mode = None

    def __init__(
        self,
        num_envs: int,
        task: TaskConfig | None = None,
        auto_reset: bool = True,
        landmark_counts: Sequence[int] | None = None,
        count_sampling: str = "episode",
        sensor_model: str | SensorModel | None = None,
        **env_kwargs: Any,
    ) -> None:
        num_envs = check_positive_int("num_envs", num_envs)
        if task is not None and not isinstance(task, TaskConfig):
            raise ValueError(f"task must be a TaskConfig, got {type(task).__name__}")
        self.task = task or make_task(**env_kwargs)
        self.sensor_model = make_sensor_model(sensor_model, self.task.sensor)
        self.tasks = self._count_tasks(self.task, landmark_counts)
        self.mixed = len(self.tasks) > 1
        self.count_sampling = count_sampling
        self.count_probs = count_probabilities([t.horizon for t in self.tasks.values()], count_sampling)
        padded = max(self.tasks.values(), key=lambda t: t.n_landmarks)
        padded = replace(padded, horizon=max(t.horizon for t in self.tasks.values()))
        super().__init__(num_envs, observation_space(padded), spaces.Box(-1.0, 1.0, (2,), np.float32))
        n, h, b = padded.n_landmarks, padded.horizon, num_envs
        self._rngs: list[np.random.Generator | None] = [None] * b
        self.mask = np.ones((b, n), dtype=bool)
        self.horizon = np.full(b, self.task.horizon, dtype=np.int64)
        self.landmarks = np.zeros((b, n, 2))
        self.agent = np.zeros((b, 2))
        self.mean = np.zeros((b, n, 2))
        self.info = np.ones((b, n, 2))
        self.sensed_info = np.ones((b, n, 2))
        self.sensed_return = np.zeros(b)
        self.measured_info = np.ones((b, n, 2))
        self.measured_info_return = np.zeros(b)
        self.pose_error = np.zeros((b, 6))
        self.draws = {k: np.zeros((b, *shape)) for k, shape in self.sensor_model.draw_shapes(h, n).items()}
        self._slots = np.arange(n)
        self.meas_noise = np.zeros((b, h, n, 2))
        self.motion_noise = np.zeros((b, h, 2))
        self.t = np.zeros(b, dtype=np.int64)
        self._actions: np.ndarray | None = None
        self._rows = np.arange(b)
        self.auto_reset = auto_reset

    @staticmethod
    def _count_tasks(task: TaskConfig, counts: Sequence[int] | None) -> dict[int, TaskConfig]:
        if not counts:
            return {task.n_landmarks: task}
        counts = sorted({check_positive_int("landmark_counts", c) for c in counts})
        return {c: task.for_landmark_count(c) for c in counts}

    # -- resets -------------------------------------------------------------------
    def _reset_env(self, i: int) -> None:
        seed = self._seeds[i]
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(seed)
        rng = self._rngs[i]
        if self.mixed:
            if self._options[i]:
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
        ep = sample_episode(rng, task, **parse_reset_options(self._options[i], task))
        draws = self.sensor_model.draw(rng, h, n)
        for array in (self.landmarks, self.mean, self.info, self.sensed_info, self.measured_info, self.meas_noise,
                      self.motion_noise, *self.draws.values()):  # fmt: skip
            array[i] = 0.0
        for name, values in draws.items():
            self.draws[name][i][tuple(slice(0, s) for s in values.shape)] = values
        pose = self.sensor_model.pose
        self.pose_error[i] = pose_error_start(pose.error, draws["pose"][0]) if pose.enabled else 0.0
        self.landmarks[i, :n], self.agent[i], self.mean[i, :n], self.info[i, :n] = (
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
        self._seeds[i] = None
        self._options[i] = {}

    def reset(self) -> np.ndarray:
        for i in range(self.num_envs):
            self._reset_env(i)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs()

    # -- stepping -------------------------------------------------------------------
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_actions(actions, self.num_envs)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("call step_async() before step_wait()")
        task, rows, k = self.task, self._rows, self.t
        if np.any(k >= self.horizon):
            raise RuntimeError("some environments finished their episode; call reset() first")
        mask = self.mask if self.mixed else None
        # docs/METHOD.md §3 order: move, measure, Kalman mean update, soft information update,
        # reward; then the sensed information of what was measured (§4).
        start = self.agent
        self.agent = move(self.agent, self._actions, task.action_scale, self.motion_noise[rows, k])
        model, pose = self.sensor_model, self.sensor_model.pose
        if pose.enabled:
            dt = pose.durations(np.linalg.norm(self.agent - start, axis=-1))
            self.pose_error = pose_error_advance(self.pose_error, dt, pose.error, self.draws["pose"][rows, k + 1])
        draws = {name: v[rows, k] for name, v in self.draws.items() if name != "pose"}
        reading = model.sense(self.agent, self.landmarks, self.meas_noise[rows, k], draws, self.pose_error, self._slots)
        measured, z = reading.measured, reading.z
        var = None if reading.variance is None else reading.variance[..., None]
        belief = filter_update(self.estimated_agent, self.mean, self.info, z, measured, task.sensor, var, mask=mask)
        self.mean, self.info = belief.mean, belief.info
        sensed = sensed_update(self.sensed_info, measured, task.sensor, mask=mask)
        self.sensed_info = sensed.info
        sensed_rewards = sensed.gains.sum(axis=-1)
        self.sensed_return += sensed_rewards
        honest = sensed_update(self.measured_info, measured, task.sensor, var, mask=mask)
        self.measured_info = honest.info
        self.measured_info_return += honest.gains.sum(axis=-1)
        self.t += 1
        rewards = belief.gains.sum(axis=-1).astype(np.float32)
        dones = self.t >= self.horizon
        obs = self._obs()
        counts = self.mask.sum(axis=1)
        # The sensed keys of the gymnasium environment's step info, per environment.
        infos: list[dict[str, Any]] = [
            {
                "sensed_gain": sensed.gains[i, : counts[i]].copy(),
                "sensed_reward": float(sensed_rewards[i]),
                "sensed_return": float(self.sensed_return[i]),
                "sensed_info_return": float(self.measured_info_return[i]),
            }
            for i in range(self.num_envs)
        ]
        if dones.any():
            # Padding slots hold 0 for both truth and estimate, so rescale to the real coordinates.
            mae = mean_absolute_error(self.landmarks, self.mean) * self.mask.shape[1] / counts
            for i in np.flatnonzero(dones):
                infos[i].update(
                    {
                        "terminal_observation": obs[i].copy(),
                        "TimeLimit.truncated": False,
                        "mae": float(mae[i]),
                    }
                )
                if self.auto_reset:
                    self._reset_env(i)
                    obs[i] = obs_layout.build(self.estimated_agent[i], self.info[i], self.mean[i])
        self._actions = None
        return obs, rewards, dones, infos

    @property
    def estimated_agent(self) -> np.ndarray:
        """Where each robot believes it is (num_envs, 2): the truth plus its navigation error's planar part."""
        return self.agent + self.pose_error[:, :2]

    def _obs(self) -> np.ndarray:
        return obs_layout.build(self.estimated_agent, self.info, self.mean)
