"""``LandmarkLocalization2D-v0``: active landmark localization in the plane (docs/METHOD.md §1).

A thin gymnasium adapter over the task core :mod:`sim.landmark_task`: the
environment holds one episode's state and steps it through the same pure functions
and the same sensor model object as the batched :class:`~sim.vec_env.LandmarkVecEnv`.
Subclasses change the sensor alone (:meth:`LandmarkLocalization2DEnv._sense`), as
the MuJoCo environment does, so filter, reward, sensed information and observation
are the same code.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

from sim import observation as obs_layout
from sim.config import TaskConfig
from sim.dynamics import Episode, check_action, parse_reset_options
from sim.landmark_task import (
    TASK_KEYWORDS,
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
from sim.render2d import render_frame
from sim.sensor_model import Reading, SensorModel, make_sensor_model

__all__ = [
    "TASK_KEYWORDS",
    "LandmarkLocalization2DEnv",
    "check_action",
    "make_task",
    "make_time_limited",
    "mean_absolute_error",
    "observation_space",
]


class LandmarkLocalization2DEnv(gym.Env):
    """Fly a point robot with velocity commands to localize n landmarks (docs/METHOD.md §1-§4).

    ## Action space

    ``Box(-1, 1, (2,), float32)``; values outside [−1, 1] are clipped.

    | Num | Action                      | Min | Max | Unit                          |
    |-----|-----------------------------|-----|-----|-------------------------------|
    | 0   | velocity command along x    | -1  | 1   | ``action_scale`` m per step   |
    | 1   | velocity command along y    | -1  | 1   | ``action_scale`` m per step   |

    ## Observation space

    ``Box(2 + 4n, float32)``, ``s = [x̂, diag(Y), μ]`` (layout: :mod:`sim.observation`);
    the bounds come from the task (:attr:`TaskConfig.position_limit`, :meth:`TaskConfig.info_limit`).

    | Num            | Observation                                       | Min     | Max         | Unit |
    |----------------|---------------------------------------------------|---------|-------------|------|
    | 0, 1           | estimated robot position x̂ (x, y)                 | −limit  | limit       | m    |
    | 2 + 2j, 3 + 2j | information Y of landmark j (xx, yy)              | 0       | info limit  | 1/m² |
    | 2 + 2n + 2j, … | estimate μ of landmark j (x, y)                   | −limit  | limit       | m    |

    ## Rewards

    The log-det gain of the information, log det Y' − log det Y, summed over the
    landmarks (docs/METHOD.md §3); ``info["reward_terms"]`` holds the per-landmark terms.

    ## Episode end

    Terminated after ``horizon`` steps (the task's finite horizon); never truncated
    by the environment itself (``make_time_limited`` adds a TimeLimit at the horizon).

    ## Reset options

    ``"landmarks"`` (n×2), ``"agent"`` ([x, y]) and ``"info"`` (scalar, n values or
    n×2) fix parts of an episode; positions must lie within :meth:`TaskConfig.reset_limits`.

    ## Info

    | Key                    | Type               | Meaning                                                    |
    |------------------------|--------------------|------------------------------------------------------------|
    | ``landmarks``          | float (n, 2)       | true landmark positions, m                                 |
    | ``estimates``          | float (n, 2)       | estimates μ, m                                             |
    | ``information``        | float (n, 2)       | information Y, 1/m²                                        |
    | ``sensed_information`` | float (n, 2)       | Yₛ: Y₀ plus M = I / σ² per landmark actually measured      |
    | ``sensed_return``      | float              | log det Yₛ − log det Y₀ so far (0 at reset)                |
    | ``measured_information`` | float (n, 2)     | Y₀ plus I / V per detection with its own V                 |
    | ``sensed_info_return`` | float              | its log-det gain so far                                    |
    | ``agent``              | float (2,)         | true robot position, m                                     |
    | ``estimated_agent``    | float (2,)         | the robot's estimate of it, m                              |
    | ``mae``                | float              | mean absolute error of μ over all coordinates, m           |
    | ``reward_terms``       | {str: float}       | step only: per-landmark log-det gains, summing to the reward |
    | ``measured``           | bool (n,)          | step only: which landmarks were measured                   |
    | ``measured_in_fov``    | bool (n,)          | step only: measured with the true centre in the hard FoV   |
    | ``measurements``       | {int: float (2,)}  | step only: the measured centres by landmark index, m       |
    | ``meas_var``           | float (n,) or None | step only: per-axis V of each reading (None: σ²), m²       |
    | ``sensed_gain``        | float (n,)         | step only: per-landmark gain of Yₛ (0 where not measured)  |
    | ``sensed_reward``      | float              | step only: their sum                                       |
    | ``sensed_info_gain``   | float (n,)         | step only: per-landmark gain of the I / V information      |

    The sensed information (docs/METHOD.md §4) is kept beside Y for evaluation only:
    the paper's reward and the sensed reward count information in the same unit and
    differ only in what the sensor really saw. The robot uses its estimated position
    (:attr:`estimated_agent`, the truth plus the sensor model's navigation error) for
    the observation, the soft-FoV information update and the reward.

    Args:
        render_mode: ``None`` or ``"rgb_array"``.
        task: A full :class:`TaskConfig`; then no task keywords may be given.
        sensor_model: ``"paper"`` (default: the paper's analytic sensor), the name
            of a MuJoCo preset (its calibrated 2-D twin, which needs the camera
            footprint as FoV: ``fov_shape="square"``, ``fov_size=2``), the path of
            a twin calibration file, or a :class:`~sim.sensor_model.SensorModel`
            (:mod:`sim.sensor_model`).
        **task_settings: Task keywords, keyword-only (:data:`TASK_KEYWORDS`: the
            fields of :class:`TaskConfig` and :class:`SensorConfig`, e.g.
            ``n_landmarks``, ``horizon``, ``sigma``, ``fov_shape``;
            :func:`sim.landmark_task.make_task`).

    Raises:
        TypeError: For a positional argument or an unknown keyword (listing the valid ones).
        ValueError: For a setting out of range.

    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        *,
        render_mode: str | None = None,
        task: TaskConfig | None = None,
        sensor_model: str | SensorModel | None = None,
        **task_settings: Any,
    ) -> None:
        if task is not None and not isinstance(task, TaskConfig):
            raise ValueError(f"task must be a TaskConfig, got {type(task).__name__}")
        if task is not None and task_settings:
            raise TypeError(f"give a task or task keywords, not both (got task and {sorted(task_settings)})")
        self.task = task or make_task(**task_settings)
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

        Called once a step, after the move (:attr:`agent`, :attr:`pose_error` are
        the new ones) and before the belief update (:attr:`mean`, :attr:`info` are
        the old ones), with :attr:`t` the index of the step.

        Returns:
            The :class:`~sim.sensor_model.Reading`: which landmarks were measured,
            their centres, the per-axis V of each (None: σ²), and which true
            centres lie in the hard FoV.

        """
        ep, t = self._episode, self.t
        return sense(self.sensor_model, self.agent, ep.landmarks, ep.meas_noise[t], step_draws(self._draws, t),
                     self.pose_error)  # fmt: skip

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
        start = start_episode(self.np_random, self.task, self.sensor_model, fixed)
        self._episode, self._draws, self.pose_error = start.episode, start.draws, start.pose_error
        self.t = 0
        self.agent = self._episode.agent.copy()
        self.mean = self._episode.mean.copy()
        self.information = self._episode.info.copy()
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
        ep, task, t = self._episode, self.task, self.t
        pose_draw = self._draws["pose"][t + 1] if "pose" in self._draws else None
        self.agent, self.pose_error = move_robot(self.agent, self.pose_error, action, ep.motion_noise[t], pose_draw,
                                                 task.action_scale, self.sensor_model.pose)  # fmt: skip
        self._on_move()
        reading = self._sense()
        belief = Belief(self.mean, self.information, self.sensed_info, self.measured_info)
        out = update_belief(belief, reading, self.estimated_agent, task.sensor)
        self.mean, self.information = out.belief.mean, out.belief.info
        self.sensed_info, self.measured_info = out.belief.sensed_info, out.belief.measured_info
        sensed_reward = float(out.sensed_reward)
        self.sensed_return += sensed_reward
        self.measured_info_return += float(out.measured_reward)
        self.t += 1
        self._trajectory.append(self.agent.copy())
        measured, z, meas_var = reading.measured, reading.z, reading.variance
        info = self._info_dict()
        info.update(
            reward_terms=dict(zip(_reward_keys(len(out.gains)), out.gains.tolist(), strict=True)),
            measured=np.array(measured, dtype=bool),
            measured_in_fov=np.array(measured & reading.in_fov, dtype=bool),
            measurements={int(j): z[j].copy() for j in np.flatnonzero(measured)},
            meas_var=None if meas_var is None else np.array(meas_var, dtype=float),
            sensed_gain=out.sensed_gains,
            sensed_reward=sensed_reward,
            sensed_info_gain=out.measured_gains,
        )
        return self._obs(), float(out.reward), self.t >= task.horizon, False, info

    def _on_move(self) -> None:
        """Called once the step has moved the agent (``self.agent``), before it senses; a subclass may act on it.

        The MuJoCo environment flies its quadrotor here, so the one move of the
        task's kinematics is the one it flies.
        """

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._episode is None:
            return None
        return render_frame(
            landmarks=self._episode.landmarks,
            mean=self.mean,
            info=self.information,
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
        return obs_layout.build(self.estimated_agent, self.information, self.mean)

    def _info_dict(self) -> dict[str, Any]:
        return {
            "landmarks": self._episode.landmarks.copy(),
            "estimates": self.mean.copy(),
            "information": self.information.copy(),
            "sensed_information": self.sensed_info.copy(),
            "sensed_return": self.sensed_return,
            "measured_information": self.measured_info.copy(),
            "sensed_info_return": self.measured_info_return,
            "agent": self.agent.copy(),
            "estimated_agent": self.estimated_agent.copy(),
            "mae": float(mean_absolute_error(self._episode.landmarks, self.mean)),
        }


@functools.lru_cache(maxsize=64)
def _reward_keys(n: int) -> tuple[str, ...]:
    """The ``reward_terms`` keys of ``n`` landmarks, ``landmark_0`` … (built once per count: every step uses them)."""
    return tuple(f"landmark_{j}" for j in range(n))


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
