"""``LandmarkLocalization2D-v0``: active landmark localization in the plane (SPEC §1).

The environment only holds state; every computation is a pure function of
``sim.dynamics``, ``sim.fov`` and ``sim.information``. Subclasses change the
sensor alone (:meth:`LandmarkLocalization2DEnv._sense`), as the MuJoCo
environment does, so filter, reward and observation are the same code.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.config import SensorConfig, TaskConfig
from sim.dynamics import (
    Episode,
    move,
    observation,
    parse_reset_options,
    sample_episode,
    sense_analytic,
)
from sim.information import filter_update
from sim.render2d import render_frame


def make_task(
    n_landmarks: int = 5,
    horizon: int | None = None,
    bound: float | None = None,
    fov_shape: str = "disc",
    fov_size: float = 2.0,
    sigma: float = 0.5,
    kappa: float = 0.5,
    motion_noise: float = 0.0,
    init_info: float | list[float] | tuple[float, ...] = 0.5,
    high_info_prob: float = 0.0,
    high_info: float = 25.0,
) -> TaskConfig:
    """Build a :class:`TaskConfig` from the environment's keyword arguments.

    ``horizon`` and ``bound`` default to the SPEC preset of ``n_landmarks``;
    ``high_info_prob`` and ``high_info`` randomize the initial information for
    training (see :class:`TaskConfig`).
    """
    base = TaskConfig.preset(n_landmarks)
    info = tuple(float(v) for v in init_info) if isinstance(init_info, (list, tuple)) else init_info
    return TaskConfig(
        n_landmarks=n_landmarks,
        horizon=base.horizon if horizon is None else horizon,
        bound=base.bound if bound is None else bound,
        motion_noise=motion_noise,
        init_info=info,
        high_info_prob=high_info_prob,
        high_info=high_info,
        sensor=SensorConfig(sigma=sigma, kappa=kappa, fov_shape=fov_shape, fov_size=fov_size),
    )


def observation_space(task: TaskConfig) -> spaces.Box:
    """The Box of s = [x, diag(Y), μ] with finite bounds derived from the task."""
    n, pos, info = task.n_landmarks, task.position_limit, task.info_limit()
    low = np.concatenate([np.full(2, -pos), np.zeros(2 * n), np.full(2 * n, -pos)])
    high = np.concatenate([np.full(2, pos), np.full(2 * n, info), np.full(2 * n, pos)])
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


def check_action(action: Any) -> np.ndarray:
    """Validate an action: two finite numbers (values outside [−1, 1] are clipped)."""
    arr = np.asarray(action, dtype=float)
    if arr.shape != (2,):
        raise ValueError(f"action must have shape (2,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite, got {arr.tolist()}; allowed: two numbers in [-1, 1]")
    return arr


def mean_absolute_error(landmarks: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """SPEC's MAE: mean absolute error over all landmark coordinates, (..., n, 2) -> (...)."""
    return np.abs(landmarks - mean).mean(axis=(-2, -1))


class LandmarkLocalization2DEnv(gym.Env):
    """Fly a point robot with velocity commands to localize n landmarks.

    Observation ``[x, diag(Y), μ]`` (2 + 4n, float32); action in [−1, 1]²,
    scaled by ``action_scale`` (3 m a step). The episode terminates after
    ``horizon`` steps; the reward is the log-det gain of the information.

    ``reset(options=...)`` accepts ``"landmarks"`` (n×2), ``"agent"`` ([x, y])
    and ``"info"`` (scalar, n values or n×2) to fix an episode.

    ``info`` of ``step`` carries ``reward_terms`` (per-landmark log-det gains,
    summing to the reward), ``landmarks``, ``estimates``, ``information``,
    ``measured`` (bool per landmark), ``measurements`` ({landmark index: [x, y]} for
    the measured ones) and ``mae``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        n_landmarks: int = 5,
        horizon: int | None = None,
        bound: float | None = None,
        fov_shape: str = "disc",
        fov_size: float = 2.0,
        sigma: float = 0.5,
        kappa: float = 0.5,
        motion_noise: float = 0.0,
        init_info: float | list[float] | tuple[float, ...] = 0.5,
        render_mode: str | None = None,
        task: TaskConfig | None = None,
    ) -> None:
        """Create the environment.

        Args:
            n_landmarks: Number of landmarks (positive).
            horizon: Episode length in steps (default: SPEC preset).
            bound: Landmark area half-width, metres (default: SPEC preset).
            fov_shape: ``"disc"`` or ``"square"``.
            fov_size: Disc radius or square half-side, metres.
            sigma: Measurement noise std, metres.
            kappa: Soft-FoV smoothing, metres.
            motion_noise: Motion noise std per axis per step, metres.
            init_info: Initial information, scalar or one value per landmark.
            render_mode: ``None`` or ``"rgb_array"``.
            task: A full :class:`TaskConfig`; overrides the other task arguments.

        """
        self.task = task or make_task(
            n_landmarks, horizon, bound, fov_shape, fov_size, sigma, kappa, motion_noise, init_info
        )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = observation_space(self.task)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._episode: Episode | None = None
        self._trajectory: list[np.ndarray] = []

    # -- the sensor: the only part a subclass replaces ---------------------------------
    def _sense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Measure from the current position.

        Returns:
            ``(measured (n,), z (n, 2), meas_var)``; ``meas_var`` None means σ².

        """
        ep = self._episode
        measured, z = sense_analytic(self.agent, ep.landmarks, ep.meas_noise[self.t], self.task.sensor)
        return measured, z, None

    def _on_reset(self) -> None:
        """Hook for subclasses to sync their own state after a reset."""

    # -- gymnasium API ------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        fixed = parse_reset_options(options or {}, self.task.n_landmarks)
        self._episode = sample_episode(self.np_random, self.task, **fixed)
        self.t = 0
        self.agent = self._episode.agent.copy()
        self.mean = self._episode.mean.copy()
        self.info = self._episode.info.copy()
        self._trajectory = [self.agent.copy()]
        self._on_reset()
        return self._obs(), self._info_dict()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        if self.t >= self.task.horizon:
            raise RuntimeError("episode is over (horizon reached); call reset()")
        action = check_action(action)
        ep, task = self._episode, self.task
        # SPEC §1 order: move, measure, Kalman mean update, soft information update, reward.
        self.agent = move(self.agent, action, task.action_scale, ep.motion_noise[self.t])
        measured, z, meas_var = self._sense()
        belief = filter_update(self.agent, self.mean, self.info, z, measured, task.sensor, meas_var)
        self.mean, self.info = belief.mean, belief.info
        self.t += 1
        self._trajectory.append(self.agent.copy())
        terms = {f"landmark_{j}": float(g) for j, g in enumerate(belief.gains)}
        info = self._info_dict()
        info.update(
            reward_terms=terms,
            measured=measured.copy(),
            measurements={int(j): z[j].copy() for j in np.flatnonzero(measured)},
        )
        return self._obs(), float(belief.gains.sum()), self.t >= task.horizon, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._episode is None:
            return None
        return render_frame(
            landmarks=self._episode.landmarks,
            mean=self.mean,
            info=self.info,
            trajectory=self._trajectory,
            sensor=self.task.sensor,
            bound=self.task.bound,
            title=f"step {self.t}/{self.task.horizon}",
        )

    # -- helpers ------------------------------------------------------------------
    @property
    def landmarks(self) -> np.ndarray:
        """True landmark positions of the current episode (n, 2)."""
        return self._episode.landmarks

    @property
    def trajectory(self) -> np.ndarray:
        """Agent positions since reset, (t + 1, 2)."""
        return np.array(self._trajectory)

    def _obs(self) -> np.ndarray:
        return observation(self.agent, self.info, self.mean)

    def _info_dict(self) -> dict[str, Any]:
        return {
            "landmarks": self._episode.landmarks.copy(),
            "estimates": self.mean.copy(),
            "information": self.info.copy(),
            "agent": self.agent.copy(),
            "mae": float(mean_absolute_error(self._episode.landmarks, self.mean)),
        }
