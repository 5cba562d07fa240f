"""The plumbing every batched environment of the project shares: an SB3 ``VecEnv`` stepped as arrays.

A subclass holds its environments' state as arrays with a leading batch dimension
and steps them through its task's pure functions; this base class does the rest
the same way for every task: one generator per environment (seeded by SB3's
:meth:`~stable_baselines3.common.vec_env.VecEnv.seed` exactly as a single
environment is by ``reset(seed=...)``), resets, action checks, the step's guard
and the end of an episode (``terminal_observation``, auto reset).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sim.config import check_positive_int
from sim.dynamics import check_actions


def batchable_env(env: gym.Env, base: type, hook: str, sensor: str) -> Any:
    """``env`` unwrapped, checked to be a ``base`` that senses through its sensor object.

    A batched environment copies a single one's task and sensor object; an env that
    overrides its sensing ``hook`` (a rendered sensor) steps one environment and
    cannot be copied into a batch.

    Args:
        env: A gymnasium environment (unwrapped or not).
        base: The single environment's class.
        hook: The name of its sensing hook, e.g. ``"_sense"``.
        sensor: What to give instead, for the error message.

    Raises:
        ValueError: If ``env`` is not a ``base`` or overrides ``hook``.

    """
    env = getattr(env, "unwrapped", env)
    if not isinstance(env, base):
        raise ValueError(f"env must be a {base.__name__}, got {type(env).__name__}")
    if getattr(type(env), hook) is not getattr(base, hook):
        raise ValueError(
            f"{type(env).__name__} senses through its own {hook}, which cannot run batched; "
            f"give its sensor as {sensor} (sensor_model=...) to train on it"
        )
    return env


class ArrayVecEnv(VecEnv):
    """A batched environment whose environments share one configuration and step as arrays.

    Attributes are read once for all environments and there are no per-environment
    objects to call or wrap. Subclasses implement :meth:`_start_env` (draw one
    environment's episode), :meth:`_step` (advance all of them) and :meth:`_obs`,
    and keep :attr:`t` and :attr:`horizon` (steps taken and episode lengths, (B,)).

    Args:
        num_envs: Number of environments (positive).
        observation_space: One environment's observation space.
        action_space: One environment's action space.
        auto_reset: Reset an environment as soon as its episode ends (SB3's convention).

    """

    render_mode = None
    t: np.ndarray
    horizon: np.ndarray

    def __init__(
        self, num_envs: int, observation_space: spaces.Space, action_space: spaces.Space, auto_reset: bool
    ) -> None:
        super().__init__(check_positive_int("num_envs", num_envs), observation_space, action_space)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._rows = np.arange(self.num_envs)
        self._actions: np.ndarray | None = None
        self.auto_reset = auto_reset

    # -- what a task implements ---------------------------------------------------------
    def _start_env(self, i: int, rng: np.random.Generator, options: dict[str, Any]) -> None:
        """Draw environment ``i``'s next episode from its generator, honouring its reset ``options``."""
        raise NotImplementedError

    def _step(self, actions: np.ndarray) -> VecEnvStepReturn:
        """Advance every environment by its checked action (B, 2); SB3's step return."""
        raise NotImplementedError

    def _obs(self) -> VecEnvObs:
        """The observations of all environments now."""
        raise NotImplementedError

    # -- resets and steps -----------------------------------------------------------------
    def _reset_env(self, i: int) -> None:
        """Start environment ``i``'s next episode; a seed or options given to it apply to this episode only."""
        seed = self._seeds[i]
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(seed)
        self._start_env(i, self._rngs[i], self._options[i])
        self._seeds[i] = None
        self._options[i] = {}

    def reset(self) -> VecEnvObs:
        for i in range(self.num_envs):
            self._reset_env(i)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_actions(actions, self.num_envs)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("call step_async() before step_wait()")
        if np.any(self.t >= self.horizon):
            raise RuntimeError("some environments finished their episode; call reset() first")
        result = self._step(self._actions)
        self._actions = None
        return result

    def _end_episodes(
        self,
        dones: np.ndarray,
        obs: VecEnvObs,
        infos: list[dict[str, Any]],
        summary: Callable[[np.ndarray], list[dict[str, Any]]],
    ) -> VecEnvObs:
        """Close the episodes that ended: SB3's terminal keys and ``summary``'s in their infos, then auto reset.

        Args:
            dones: Which environments ended their episode (B,).
            obs: The step's observations (the terminal ones of those environments).
            infos: The step's infos, updated in place.
            summary: The task's end-of-episode keys, one dict per ended environment
                (given their indices, computed before any reset).

        Returns:
            The observations to return: after the resets, the first of each new episode.

        """
        ended = np.flatnonzero(dones)
        if ended.size == 0:
            return obs
        for i, extra in zip(ended, summary(ended), strict=True):
            terminal = {k: v[i].copy() for k, v in obs.items()} if isinstance(obs, dict) else obs[i].copy()
            infos[i].update({"terminal_observation": terminal, "TimeLimit.truncated": False, **extra})
        if not self.auto_reset:
            return obs
        for i in ended:
            self._reset_env(int(i))
        return self._obs()

    # -- SB3's per-environment API ----------------------------------------------------------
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
