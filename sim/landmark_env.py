"""``LandmarkLocalization2D-v0``: active landmark localization in the plane (docs/METHOD.md §1).

The environment only holds state; every computation is a pure function of
``sim.dynamics``, ``sim.fov`` and ``sim.information``. Subclasses change the
sensor alone (:meth:`LandmarkLocalization2DEnv._sense`), as the MuJoCo
environment does, so filter, reward, sensed information and observation are the
same code.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

from perception.pose import pose_error_advance, pose_error_start
from sim import observation as obs_layout
from sim.config import SensorConfig, TaskConfig
from sim.dynamics import Episode, as_numbers, move, parse_reset_options, sample_episode
from sim.information import filter_update, sensed_update
from sim.render2d import render_frame
from sim.sensor_model import Reading, SensorModel, make_sensor_model


def make_task(
    n_landmarks: int = 5,
    *,
    horizon: int | None = None,
    bound: float | None = None,
    fov_shape: str = "disc",
    fov_size: float = 2.0,
    sigma: float = 0.5,
    kappa: float = 0.5,
    motion_noise: float = 0.0,
    init_info: float | Sequence[float] | np.ndarray = 0.5,
    high_info_prob: float = 0.0,
    high_info: float = 25.0,
) -> TaskConfig:
    """Build a :class:`TaskConfig` from the environment's keyword arguments (keyword-only after ``n_landmarks``).

    ``horizon`` and ``bound`` default to the preset of ``n_landmarks``
    (docs/METHOD.md §1); ``init_info`` is one number for every landmark or one per
    landmark (a list, tuple or 1-D array); ``high_info_prob`` and ``high_info``
    randomize the initial information for training (see :class:`TaskConfig`).
    Numpy scalars are accepted wherever numbers are.

    Raises:
        ValueError: Naming the first setting out of its allowed range.

    """
    base = TaskConfig.preset(n_landmarks)
    if isinstance(init_info, np.ndarray):
        if init_info.ndim > 1:
            raise ValueError(f"init_info must be a number or one number per landmark, got shape {init_info.shape}")
        init_info = init_info.item() if init_info.ndim == 0 else tuple(init_info.tolist())
    elif isinstance(init_info, (list, tuple)):
        init_info = tuple(init_info)
    return TaskConfig(
        n_landmarks=n_landmarks,
        horizon=base.horizon if horizon is None else horizon,
        bound=base.bound if bound is None else bound,
        motion_noise=motion_noise,
        init_info=init_info,
        high_info_prob=high_info_prob,
        high_info=high_info,
        sensor=SensorConfig(sigma=sigma, kappa=kappa, fov_shape=fov_shape, fov_size=fov_size),
    )


def observation_space(task: TaskConfig) -> spaces.Box:
    """The Box of s = [x, diag(Y), μ] with finite bounds derived from the task."""
    n, pos, info = task.n_landmarks, task.position_limit, task.info_limit()
    low = obs_layout.build(np.full(2, -pos), np.zeros((n, 2)), np.full((n, 2), -pos))
    high = obs_layout.build(np.full(2, pos), np.full((n, 2), info), np.full((n, 2), pos))
    return spaces.Box(low, high, dtype=np.float32)


def check_action(action: Any) -> np.ndarray:
    """Validate an action: two finite real numbers (values outside [−1, 1] are clipped).

    Strings and booleans are refused, even numeric ones (``"0.5"``); a numeric numpy
    array, what a policy returns, takes the fast path of :func:`sim.dynamics.as_numbers`.

    Raises:
        ValueError: For a non-number, a shape other than (2,) or a non-finite entry.

    """
    arr = as_numbers(action, "action")
    if arr.shape != (2,):
        raise ValueError(f"action must have shape (2,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite, got {arr.tolist()}; allowed: two numbers in [-1, 1]")
    return arr


def mean_absolute_error(landmarks: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """The reported MAE: mean absolute error over all landmark coordinates, (..., n, 2) -> (...)."""
    return np.abs(landmarks - mean).mean(axis=(-2, -1))


class LandmarkLocalization2DEnv(gym.Env):
    """Fly a point robot with velocity commands to localize n landmarks.

    Observation ``[x, diag(Y), μ]`` (2 + 4n, float32; layout: :mod:`sim.observation`);
    action in [−1, 1]², scaled by ``action_scale`` (3 m a step). The episode
    terminates after ``horizon`` steps; the reward is the log-det gain of the
    information Y (docs/METHOD.md §3).

    ``reset(options=...)`` accepts ``"landmarks"`` (n×2), ``"agent"`` ([x, y])
    and ``"info"`` (scalar, n values or n×2) to fix an episode; positions must lie
    within :meth:`TaskConfig.reset_limits`.

    ``info`` of ``reset`` and ``step`` carries ``landmarks``, ``estimates``,
    ``information`` (Y, n×2), ``sensed_information`` (Yₛ, n×2), ``agent``, ``mae``
    and ``sensed_return``; ``step`` adds ``reward_terms`` (per-landmark log-det
    gains of Y, summing to the reward), ``measured`` (bool per landmark),
    ``measurements`` ({landmark index: [x, y]} for the measured ones),
    ``sensed_gain`` and ``sensed_reward``.

    The sensed information (docs/METHOD.md §4) is kept beside Y for evaluation
    only: Yₛ starts at Y₀ and grows by the reward's M = I / σ² for each landmark
    actually measured (:func:`sim.information.sensed_update`), whatever variance
    the sensor reports, so the paper's reward and the sensed reward count
    information in the same unit and differ only in what the sensor really saw. ``sensed_gain`` is its per-landmark
    log-det gain of the step (float array (n,), 0 where not measured),
    ``sensed_reward`` their sum (float), ``sensed_return`` the sum of
    ``sensed_reward`` over the episode so far (float; 0 at reset), i.e.
    log det Yₛ − log det Y₀. Beside it, ``measured_information`` grows by I / V
    with each detection's own V (``sensed_info_gain`` per step and landmark,
    ``sensed_info_return`` so far); ``measured_in_fov`` marks the detections
    whose true centre lay in the hard FoV of the true position.

    The robot uses its estimated position (:attr:`estimated_agent`, the truth
    plus the sensor model's navigation error) for the observation, the soft-FoV
    information update and the reward; ``info["agent"]`` is the truth and
    ``info["estimated_agent"]`` the estimate.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        n_landmarks: int = 5,
        *,
        horizon: int | None = None,
        bound: float | None = None,
        fov_shape: str = "disc",
        fov_size: float = 2.0,
        sigma: float = 0.5,
        kappa: float = 0.5,
        motion_noise: float = 0.0,
        init_info: float | Sequence[float] | np.ndarray = 0.5,
        high_info_prob: float = 0.0,
        high_info: float = 25.0,
        render_mode: str | None = None,
        task: TaskConfig | None = None,
        sensor_model: str | SensorModel | None = None,
    ) -> None:
        """Create the environment.

        Args:
            n_landmarks: Number of landmarks (positive).
            horizon: Episode length in steps (default: the preset's).
            bound: Landmark area half-width, metres (default: the preset's).
            fov_shape: ``"disc"`` or ``"square"``.
            fov_size: Disc radius or square half-side, metres.
            sigma: Measurement noise std, metres.
            kappa: Soft-FoV smoothing, metres.
            motion_noise: Motion noise std per axis per step, metres.
            init_info: Initial information, scalar or one value per landmark.
            high_info_prob: Probability of one landmark starting at ``high_info``.
            high_info: That landmark's initial information, 1/m².
            render_mode: ``None`` or ``"rgb_array"``.
            task: A full :class:`TaskConfig`; overrides the other task arguments.
            sensor_model: ``"paper"`` (default: the paper's analytic sensor), the
                name of a MuJoCo preset (its calibrated 2-D twin, which needs the
                camera footprint as FoV: ``fov_shape="square"``, ``fov_size=2``),
                the path of a twin calibration file, or a
                :class:`~sim.sensor_model.SensorModel` (:mod:`sim.sensor_model`).

        """
        if task is not None and not isinstance(task, TaskConfig):
            raise ValueError(f"task must be a TaskConfig, got {type(task).__name__}")
        self.task = task or make_task(
            n_landmarks,
            horizon=horizon,
            bound=bound,
            fov_shape=fov_shape,
            fov_size=fov_size,
            sigma=sigma,
            kappa=kappa,
            motion_noise=motion_noise,
            init_info=init_info,
            high_info_prob=high_info_prob,
            high_info=high_info,
        )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.sensor_model = make_sensor_model(sensor_model, self.task.sensor)
        """Which landmarks are measured, where, with which V; the robot's navigation error."""
        self.observation_space = observation_space(self.task)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._episode: Episode | None = None
        self._trajectory: list[np.ndarray] = []

    # -- the sensor: the only part a subclass replaces ---------------------------------
    def _sense(self) -> Reading:
        """Measure from the current (true) position with :attr:`sensor_model`.

        Returns:
            The :class:`~sim.sensor_model.Reading`: which landmarks were measured,
            their centres, the per-axis V of each (None: σ²), and which true
            centres lie in the hard FoV.

        """
        ep, t = self._episode, self.t
        draws = {k: v[t] for k, v in self._draws.items() if k != "pose"}
        slots = np.arange(self.task.n_landmarks)
        return self.sensor_model.sense(self.agent, ep.landmarks, ep.meas_noise[t], draws, self.pose_error, slots)

    @property
    def estimated_agent(self) -> np.ndarray:
        """Where the robot believes it is (2,): the truth plus its navigation error's planar part.

        The observation, the soft-FoV information update and the reward use it;
        the true position (:attr:`agent`) only moves the robot, renders and scores.
        """
        return self.agent + self.pose_error[:2]

    def _on_reset(self) -> None:
        """Hook for subclasses to sync their own state after a reset."""

    # -- gymnasium API ------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        # Options first: a refused reset leaves the environment (and its generator) as it was.
        fixed = parse_reset_options(options or {}, self.task)
        super().reset(seed=seed)
        self._episode = sample_episode(self.np_random, self.task, **fixed)
        # The sensor model's own draws come after the episode's, so the 2-D part is the same under every model.
        self._draws = self.sensor_model.draw(self.np_random, self.task.horizon, self.task.n_landmarks)
        pose = self.sensor_model.pose
        self.pose_error = pose_error_start(pose.error, self._draws["pose"][0]) if pose.enabled else np.zeros(6)
        self.t = 0
        self.agent = self._episode.agent.copy()
        self.mean = self._episode.mean.copy()
        self.info = self._episode.info.copy()
        self.sensed_info = self._episode.info.copy()
        self.sensed_return = 0.0
        self.measured_info = self._episode.info.copy()
        self.measured_info_return = 0.0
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
        # docs/METHOD.md §3 order: move, measure, Kalman mean update, soft information update,
        # reward; then the sensed information of what was measured (§4).
        start = self.agent
        self.agent = move(self.agent, action, task.action_scale, ep.motion_noise[self.t])
        pose = self.sensor_model.pose
        if pose.enabled:
            dt = pose.durations(np.linalg.norm(self.agent - start))
            self.pose_error = pose_error_advance(self.pose_error, dt, pose.error, self._draws["pose"][self.t + 1])
        reading = self._sense()
        measured, z, meas_var = reading.measured, reading.z, reading.variance
        var = None if meas_var is None else np.asarray(meas_var)[..., None]
        belief = filter_update(self.estimated_agent, self.mean, self.info, z, measured, task.sensor, var)
        self.mean, self.info = belief.mean, belief.info
        # Paper's unit (M = I/σ² a detection), comparable with the reward; and I/V, what each detection carries.
        sensed = sensed_update(self.sensed_info, measured, task.sensor)
        self.sensed_info = sensed.info
        sensed_reward = float(sensed.gains.sum())
        self.sensed_return += sensed_reward
        honest = sensed_update(self.measured_info, measured, task.sensor, var)
        self.measured_info = honest.info
        self.measured_info_return += float(honest.gains.sum())
        self.t += 1
        self._trajectory.append(self.agent.copy())
        terms = {f"landmark_{j}": float(g) for j, g in enumerate(belief.gains)}
        info = self._info_dict()
        info.update(
            reward_terms=terms,
            measured=np.array(measured, dtype=bool),
            measured_in_fov=np.array(measured & reading.in_fov, dtype=bool),
            measurements={int(j): z[j].copy() for j in np.flatnonzero(measured)},
            meas_var=None if meas_var is None else np.array(meas_var, dtype=float),
            sensed_gain=sensed.gains,
            sensed_reward=sensed_reward,
            sensed_info_gain=honest.gains,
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
        return obs_layout.build(self.estimated_agent, self.info, self.mean)

    def _info_dict(self) -> dict[str, Any]:
        return {
            "landmarks": self._episode.landmarks.copy(),
            "estimates": self.mean.copy(),
            "information": self.info.copy(),
            "sensed_information": self.sensed_info.copy(),
            "sensed_return": self.sensed_return,
            "measured_information": self.measured_info.copy(),
            "sensed_info_return": self.measured_info_return,
            "agent": self.agent.copy(),
            "estimated_agent": self.estimated_agent.copy(),
            "mae": float(mean_absolute_error(self._episode.landmarks, self.mean)),
        }


def make_time_limited(**kwargs: Any) -> gym.Env:
    """Entry point of ``LandmarkLocalization2D-v0``: the environment under a TimeLimit at its own horizon.

    ``gym.make(..., horizon=500)`` thus runs 500 steps (a fixed registered limit
    would cut it short), and ``spec.max_episode_steps`` is the episode's horizon.
    The last step is ``terminated`` (the task's finite horizon, so no bootstrapping
    past it); the TimeLimit marks it ``truncated`` as well, which gymnasium and SB3
    read as a termination.
    """
    env = LandmarkLocalization2DEnv(**kwargs)
    return TimeLimit(env, max_episode_steps=env.task.horizon)
