"""``JointExploration2D-v0`` and its batched ``ExplorationVecEnv``: adapters over the joint task core.

Both hold state only and step through the task core (:mod:`sim.exploration_task`:
configuration, episodes, the pure step) with one sensor object
(:class:`~sim.exploration_task.AnalyticExplorationSensor` unless given), so they give
the same trajectories for the same seeds. The core's names stay importable from here.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sim.array_vec_env import ArrayVecEnv, batchable_env
from sim.dynamics import check_action, move
from sim.exploration import estimate_occupancy, tile_centres
from sim.exploration_task import (
    ACTION_SPACE,
    ALPHA_LAND,
    ALPHA_MAP,
    EXPLORATION_KEYWORDS,
    RESET_OPTIONS,
    TEST_LANDMARK_AREA,
    AnalyticExplorationSensor,
    ExplorationConfig,
    ExplorationEpisode,
    ExplorationReading,
    JointState,
    JointStep,
    initial_state,
    joint_observation,
    joint_step,
    joint_update,
    make_config,
    make_exploration_sensor,
    map_metrics,
    observation_space,
    parse_reset_options,
    sample_episode,
    update_from_reading,
    weighted_terms,
)
from sim.landmark_task import mean_absolute_error

__all__ = [
    "ACTION_SPACE",
    "ALPHA_LAND",
    "ALPHA_MAP",
    "EXPLORATION_KEYWORDS",
    "RESET_OPTIONS",
    "TEST_LANDMARK_AREA",
    "AnalyticExplorationSensor",
    "ExplorationConfig",
    "ExplorationEpisode",
    "ExplorationReading",
    "ExplorationVecEnv",
    "JointExploration2DEnv",
    "JointState",
    "JointStep",
    "calibrate_normalizers",
    "initial_state",
    "joint_observation",
    "joint_step",
    "joint_update",
    "make_config",
    "make_time_limited",
    "map_metrics",
    "observation_space",
    "parse_reset_options",
    "render_map",
    "sample_episode",
    "weighted_terms",
]


# -- the gymnasium environment ---------------------------------------------------------------
class JointExploration2DEnv(gym.Env):
    """Explore a tiled map and localize landmarks at once (paper Sec. III-D, IV-D; docs/METHOD.md §8).

    ## Action space

    ``Box(-1, 1, (2,), float32)``; values outside [−1, 1] are clipped.

    | Num | Action                   | Min | Max | Unit                        |
    |-----|--------------------------|-----|-----|-----------------------------|
    | 0   | velocity command along x | -1  | 1   | ``action_scale`` m per step |
    | 1   | velocity command along y | -1  | 1   | ``action_scale`` m per step |

    ## Observation space

    ``Dict`` of float32 boxes (:func:`sim.exploration_task.observation_space`):

    | Key           | Shape          | Content                                                    | Min, max |
    |---------------|----------------|------------------------------------------------------------|----------|
    | ``landmarks`` | (2 + 4n,)      | ``[x̂, diag Y, μ]`` as in ``LandmarkLocalization2D-v0``      | (a)      |
    | ``map``       | (2 · n_tiles,) | the tiles' soft visibility ξ and scaled information Ȳ, flat | 0, 1     |
    | ``time``      | (1,)           | only with ``time_input``: the share of the episode left     | 0, 1     |

    (a) positions (m) within :attr:`ExplorationConfig.position_range`, information
    (1/m²) in [0, :attr:`ExplorationConfig.landmark_info_limit`].

    ## Rewards

    ρ α_land r_land + (1 − ρ) α_map r_map, with r_land the landmarks' log-det
    information gain and r_map the tiles' (:func:`sim.exploration_task.weighted_terms`).

    ## Episode end

    Terminated after ``horizon`` steps; never truncated by the environment itself.

    ## Reset options

    ``"landmarks"`` (n×2), ``"agent"`` ([x, y]) and ``"obstacles"`` (K×4 rectangles
    [x0, y0, x1, y1]), all inside the map.

    ## Info

    | Key                      | Type              | Meaning                                                  |
    |--------------------------|-------------------|----------------------------------------------------------|
    | ``landmarks``            | float (n, 2)      | true landmark positions, m                               |
    | ``estimates``            | float (n, 2)      | estimates μ, m                                           |
    | ``information``          | float (n, 2)      | landmark information Y, 1/m²                             |
    | ``agent``                | float (2,)        | true robot position, m                                   |
    | ``estimated_agent``      | float (2,)        | the robot's estimate of it, m                            |
    | ``mae``                  | float             | mean absolute error of μ, m                              |
    | ``coverage``             | float             | share of the tiles measured at least once                |
    | ``map_error``            | float             | share of tiles estimated wrong (unknown read as free)    |
    | ``map_error_observed``   | float             | the same over the measured tiles                         |
    | ``reward_terms``         | {"land", "map"}   | step only: the weighted terms, summing to the reward     |
    | ``r_land``, ``r_map``    | float             | step only: the unweighted log-det gains                  |
    | ``measured``             | bool (n,)         | step only: which landmarks were measured                 |

    Args:
        render_mode: ``None`` or ``"rgb_array"``.
        config: A full :class:`ExplorationConfig`; then no task keywords may be given.
        sensor_model: The sensor the step reads with (an object with the
            :meth:`~sim.exploration_task.AnalyticExplorationSensor.read` method);
            default: the analytic sensor of the task's FoV. ``ExplorationVecEnv.from_env``
            hands the same object to the batched environment.
        **task_settings: Task keywords, keyword-only
            (:data:`~sim.exploration_task.EXPLORATION_KEYWORDS`: the fields of
            :class:`ExplorationConfig`, its sensor and its map, e.g. ``rho``,
            ``tile``, ``sigma``, ``map_sigma``; :func:`make_config`).

    Raises:
        TypeError: For a positional argument or an unknown keyword (listing the valid ones).
        ValueError: For a setting out of range.

    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        *,
        render_mode: str | None = None,
        config: ExplorationConfig | None = None,
        sensor_model: AnalyticExplorationSensor | None = None,
        **task_settings: Any,
    ) -> None:
        if config is not None and task_settings:
            raise TypeError(f"give a config or task keywords, not both (got config and {sorted(task_settings)})")
        self.config = config or make_config(**task_settings)
        self.sensor_model = make_exploration_sensor(sensor_model, self.config)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = observation_space(self.config)
        self.action_space = ACTION_SPACE
        self.centres = tile_centres(self.config.map)
        self._episode: ExplorationEpisode | None = None
        self.state: JointState | None = None
        self._trajectory: list[np.ndarray] = []

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        # Options first: a refused reset leaves the environment (and its generator) as it was.
        fixed = parse_reset_options(options or {}, self.config)
        super().reset(seed=seed)
        self._episode = ep = sample_episode(self.np_random, self.config, **fixed)
        self.state = initial_state(ep.agent, ep.mean, self.config, self.centres)
        self.t = 0
        self._trajectory = [ep.agent.copy()]
        return joint_observation(self.state, self.config, self.t), self._info_dict()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        action = self._checked_action(action)
        # The true position moves; the belief updates at where the robot believes it is.
        true = move(self.true_agent, action, self.config.action_scale, 0.0)
        self._on_move(true)
        reading, extra = self._read(true)
        self.state, out = update_from_reading(self.state, self._believed(true), reading, self.config, self.centres)
        return self._step_result(out, **extra)

    def _on_move(self, true: np.ndarray) -> None:
        """Hook: the robot has been commanded to its new true position ``true`` (2,); nothing to do in 2-D."""

    def _believed(self, true: np.ndarray) -> np.ndarray:
        """Where the robot believes it is at the true position ``true``: the same in 2-D."""
        return true

    def _read(self, true: np.ndarray) -> tuple[ExplorationReading, dict[str, Any]]:
        """The step's readings at the true position ``true`` and further ``info`` entries (none in 2-D)."""
        ep, t = self._episode, self.t
        reading = self.sensor_model.read(
            true, ep.landmarks, ep.occupancy, ep.meas_noise[t], ep.map_noise[t], self.centres
        )
        return reading, {}

    def _checked_action(self, action: Any) -> np.ndarray:
        """``action`` as a checked array, once the episode has begun and before its end."""
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        if self.t >= self.config.horizon:
            raise RuntimeError("episode is over (horizon reached); call reset()")
        return check_action(action)

    def _step_result(
        self, out: JointStep, **extra: Any
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Advance the clock after an update of ``self.state``; the step's return with ``extra`` in ``info``."""
        self.t += 1
        self._trajectory.append(self.true_agent.copy())
        land, mapped = weighted_terms(float(out.r_land), float(out.r_map), self.config)
        info = self._info_dict()
        info.update(
            reward_terms={"land": land, "map": mapped},
            r_land=float(out.r_land),
            r_map=float(out.r_map),
            measured=out.measured.copy(),
            **extra,
        )
        obs = joint_observation(self.state, self.config, self.t)
        return obs, land + mapped, self.t >= self.config.horizon, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._episode is None:
            return None
        return render_map(self.state, self._episode, self.config)

    @property
    def true_agent(self) -> np.ndarray:
        """The robot's true position (2,); the belief's ``state.agent`` is where it believes it is (the same in 2-D)."""
        return self.state.agent

    @property
    def episode(self) -> ExplorationEpisode:
        """The current episode (true landmarks, obstacles, noise)."""
        return self._episode

    @property
    def trajectory(self) -> np.ndarray:
        """Agent positions since reset, (t + 1, 2)."""
        return np.array(self._trajectory)

    def _info_dict(self) -> dict[str, Any]:
        s, ep = self.state, self._episode
        metrics = {k: float(v) for k, v in map_metrics(s, ep.occupancy).items()}
        return {
            "landmarks": ep.landmarks.copy(),
            "estimates": s.mean.copy(),
            "information": s.info.copy(),
            "agent": self.true_agent.copy(),
            "estimated_agent": s.agent.copy(),
            "mae": float(mean_absolute_error(ep.landmarks, s.mean)),
            **metrics,
        }


def render_map(state: JointState, episode: ExplorationEpisode, config: ExplorationConfig, px: int = 8) -> np.ndarray:
    """An RGB frame (H·px, W·px, 3), y up, of the estimated map and the landmarks.

    Tiles: grey unknown, white free, black occupied; true landmarks green, estimates
    blue, the agent red.
    """
    h, w = config.map.shape
    est = estimate_occupancy(state.map_mean, state.count).reshape(h, w)
    rgb = np.full((h, w, 3), 160, dtype=np.uint8)
    rgb[est == -1] = 255
    rgb[est == 1] = 30
    frame = np.repeat(np.repeat(rgb, px, axis=0), px, axis=1)

    def dot(p: np.ndarray, colour: tuple[int, int, int], r: int = 3) -> None:
        c, rw = int(p[0] / config.map.tile * px), int(p[1] / config.map.tile * px)
        frame[max(rw - r, 0) : max(rw + r, 0), max(c - r, 0) : max(c + r, 0)] = colour

    for y in episode.landmarks:
        dot(y, (0, 170, 0))
    for m in state.mean:
        dot(m, (0, 0, 220), 2)
    dot(state.agent, (220, 0, 0), 4)
    return np.ascontiguousarray(frame[::-1])


# -- the batched environment -----------------------------------------------------------------
class ExplorationVecEnv(ArrayVecEnv):
    """N joint exploration environments stepped as one batch through :func:`joint_step`.

    Spaces and reward are those of :class:`JointExploration2DEnv` (see its tables).
    Each environment draws its episodes from its own generator, seeded through
    :meth:`seed` (SB3) exactly as a ``JointExploration2DEnv`` is through
    ``reset(seed=...)``, so N single environments and this batch give the same
    trajectories. After a step, ``last_r_land``, ``last_r_map`` (B,) hold the
    unweighted gains and ``last_measured`` (B, n) the measured landmarks.

    ## Info (per environment, last step of an episode only)

    | Key                      | Type    | Meaning                                        |
    |--------------------------|---------|------------------------------------------------|
    | ``terminal_observation`` | dict    | the episode's last observation                 |
    | ``TimeLimit.truncated``  | bool    | False (episodes terminate)                     |
    | ``mae``                  | float   | final mean absolute error of μ, m              |
    | ``r_land``, ``r_map``    | float   | the episode's sums of the unweighted gains     |
    | ``coverage``, ``map_error``, ``map_error_observed`` | float | the final map metrics |

    Args:
        num_envs: Number of environments.
        config: The task; if None, built from ``task_settings`` as the gymnasium
            environment's keyword arguments.
        auto_reset: Reset an environment when its episode ends (SB3's convention).
        sensor_model: The sensor every step reads with, batched (as the gymnasium
            environment's ``sensor_model``; default: the analytic sensor of the task's FoV).
        **task_settings: Task keywords of :func:`make_config`.

    """

    def __init__(
        self,
        num_envs: int,
        config: ExplorationConfig | None = None,
        auto_reset: bool = True,
        sensor_model: AnalyticExplorationSensor | None = None,
        **task_settings: Any,
    ) -> None:
        if config is not None and task_settings:
            raise TypeError(f"give a config or task keywords, not both (got config and {sorted(task_settings)})")
        self.config = config or make_config(**task_settings)
        self.sensor_model = make_exploration_sensor(sensor_model, self.config)
        super().__init__(num_envs, observation_space(self.config), ACTION_SPACE, auto_reset)
        c, b = self.config, self.num_envs
        n, h, n_m = c.n_landmarks, c.horizon, c.map.n_tiles
        self.centres = tile_centres(c.map)
        self.landmarks = np.zeros((b, n, 2))
        self.occupancy = -np.ones((b, n_m))
        self.obstacles: list[np.ndarray] = [np.zeros((0, 4))] * b
        self.meas_noise = np.zeros((b, h, n, 2))
        self.map_noise = np.zeros((b, h, n_m))
        self.state = initial_state(np.zeros((b, 2)), np.zeros((b, n, 2)), c, self.centres)
        self.t = np.zeros(b, dtype=np.int64)
        self.horizon = np.full(b, c.horizon, dtype=np.int64)
        self.sum_land = np.zeros(b)
        self.sum_map = np.zeros(b)
        self.last_r_land = np.zeros(b)
        self.last_r_map = np.zeros(b)
        self.last_measured = np.zeros((b, n), dtype=bool)

    @classmethod
    def from_env(cls, env: gym.Env, num_envs: int, **options: Any) -> ExplorationVecEnv:
        """A batch of ``num_envs`` environments of ``env``'s task, reading with ``env``'s sensor object.

        Args:
            env: A joint exploration gymnasium environment (unwrapped or not).
            num_envs: Number of environments.
            **options: Further arguments of the constructor (``auto_reset``).

        Raises:
            ValueError: If ``env`` senses through its own ``_read`` (a rendered sensor, as
                the MuJoCo environment's) rather than its sensor object: that hook
                steps one environment and cannot run batched.

        """
        env = batchable_env(env, JointExploration2DEnv, "_read", "an object with a read method")
        return cls(num_envs, config=env.config, sensor_model=env.sensor_model, **options)

    def _start_env(self, i: int, rng: np.random.Generator, options: dict[str, Any]) -> None:
        ep = sample_episode(rng, self.config, **parse_reset_options(options, self.config))
        self.landmarks[i], self.occupancy[i], self.obstacles[i] = ep.landmarks, ep.occupancy, ep.obstacles
        self.meas_noise[i], self.map_noise[i] = ep.meas_noise, ep.map_noise
        fresh = initial_state(ep.agent, ep.mean, self.config, self.centres)
        for name in JointState.__dataclass_fields__:
            getattr(self.state, name)[i] = getattr(fresh, name)
        self.t[i] = 0
        self.sum_land[i] = self.sum_map[i] = 0.0

    def _obs(self) -> dict[str, np.ndarray]:
        return joint_observation(self.state, self.config, self.t)

    def _step(self, actions: np.ndarray) -> VecEnvStepReturn:
        k, rows = self.t, self._rows
        self.state, out = joint_step(
            self.state,
            actions,
            self.landmarks,
            self.occupancy,
            self.meas_noise[rows, k],
            self.map_noise[rows, k],
            self.config,
            self.centres,
            self.sensor_model,
        )
        self.t += 1
        self.last_r_land, self.last_r_map, self.last_measured = out.r_land, out.r_map, out.measured
        self.sum_land += out.r_land
        self.sum_map += out.r_map
        land, mapped = weighted_terms(out.r_land, out.r_map, self.config)
        rewards = (land + mapped).astype(np.float32)
        dones = self.t >= self.horizon
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]

        def summary(ended: np.ndarray) -> list[dict[str, Any]]:
            metrics = map_metrics(self.state, self.occupancy)
            mae = mean_absolute_error(self.landmarks, self.state.mean)
            return [
                {
                    "mae": float(mae[i]),
                    "r_land": float(self.sum_land[i]),
                    "r_map": float(self.sum_map[i]),
                    **{key: float(value[i]) for key, value in metrics.items()},
                }
                for i in ended
            ]

        obs = self._end_episodes(dones, self._obs(), infos, summary)
        return obs, rewards, dones, infos


def calibrate_normalizers(config: ExplorationConfig | None = None, episodes: int = 2000, seed: int = 0) -> dict:
    """Mean episode sums of r_land and r_map under uniform random actions, and α_map from them.

    α_land stays 1 (the landmark task's scale); α_map = E[R_land] / E[R_map] makes both
    terms equal in mean under the random policy (docs/EXPLORATION.md).
    """
    config = replace(config or ExplorationConfig(), alpha_land=1.0, alpha_map=1.0)
    venv = ExplorationVecEnv(episodes, config=config, auto_reset=False)
    venv.seed(seed)
    venv.reset()
    rng = np.random.default_rng(seed)
    for _ in range(config.horizon):
        venv.step(rng.uniform(-1.0, 1.0, size=(episodes, 2)))
    land, mapped = float(venv.sum_land.mean()), float(venv.sum_map.mean())
    return {"episodes": episodes, "seed": seed, "R_land": land, "R_map": mapped, "alpha_map": land / mapped}


def make_time_limited(**kwargs: Any) -> gym.Env:
    """Entry point of ``JointExploration2D-v0``: the environment under a TimeLimit at its own horizon."""
    env = JointExploration2DEnv(**kwargs)
    return TimeLimit(env, max_episode_steps=env.config.horizon)
