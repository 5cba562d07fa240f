"""The landmark localization task's core: its keywords, spaces and one step as pure batched functions.

``LandmarkLocalization2D-v0`` (:mod:`sim.landmark_env`) and the batched
:class:`~sim.vec_env.LandmarkVecEnv` hold state only and both step through these
functions, over leading batch dimensions, and through the same
:class:`~sim.sensor_model.SensorModel` object:

1. :func:`start_episode`: an episode, the sensor model's own draws and the start of
   the navigation error, from the episode's generator in one fixed order;
2. :func:`move_robot`: the motion and the navigation error's advance;
3. the sensor model's reading from the new position (:func:`sense`; the single
   environment's ``_sense`` hook, which the MuJoCo environment replaces);
4. :func:`update_belief`: Kalman mean, soft information update and reward, then the
   sensed information of what was measured (docs/METHOD.md §3, §4).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from perception.pose import pose_error_advance, pose_error_start
from sim import observation as obs_layout
from sim.config import SensorConfig, TaskConfig, build_config, config_keywords, preset_horizon_bound
from sim.dynamics import Episode, move, sample_episode
from sim.information import filter_update, sensed_update
from sim.sensor_model import OwnPose, Reading, SensorModel

TASK_NESTED = {"sensor": SensorConfig}
TASK_KEYWORDS: tuple[str, ...] = tuple(config_keywords(TaskConfig, TASK_NESTED))
"""The task keywords of ``LandmarkLocalization2D-v0``: the fields of :class:`~sim.config.TaskConfig`
and of its :class:`~sim.config.SensorConfig`, by name."""

ENV_ID = "LandmarkLocalization2D-v0"


def make_task(n_landmarks: int = 5, **settings: Any) -> TaskConfig:
    """A :class:`TaskConfig` from the environment's task keywords (:data:`TASK_KEYWORDS`).

    ``horizon`` and ``bound`` default to the preset of ``n_landmarks`` (None
    too; docs/METHOD.md §1); every other field to its dataclass default.
    ``init_info`` is one number for every landmark or one per landmark (a list,
    tuple or 1-D array). Numpy scalars are accepted wherever numbers are.

    Raises:
        TypeError: For a keyword that is no field, listing the valid ones.
        ValueError: Naming the first setting out of its allowed range.

    """
    horizon, bound = preset_horizon_bound(n_landmarks)
    values = {"n_landmarks": n_landmarks, **settings}
    if values.get("horizon") is None:
        values["horizon"] = horizon
    if values.get("bound") is None:
        values["bound"] = bound
    init_info = values.get("init_info")
    if isinstance(init_info, np.ndarray):
        if init_info.ndim > 1:
            raise ValueError(f"init_info must be a number or one number per landmark, got shape {init_info.shape}")
        values["init_info"] = init_info.item() if init_info.ndim == 0 else tuple(init_info.tolist())
    elif isinstance(init_info, list):
        values["init_info"] = tuple(init_info)
    return build_config(TaskConfig, TASK_NESTED, values, ENV_ID)


def observation_space(task: TaskConfig) -> spaces.Box:
    """The Box of s = [x, diag(Y), μ] with finite bounds derived from the task."""
    n, pos, info = task.n_landmarks, task.position_limit, task.info_limit()
    low = obs_layout.build(np.full(2, -pos), np.zeros((n, 2)), np.full((n, 2), -pos))
    high = obs_layout.build(np.full(2, pos), np.full((n, 2), info), np.full((n, 2), pos))
    return spaces.Box(low, high, dtype=np.float32)


def mean_absolute_error(landmarks: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """The reported MAE: mean absolute error over all landmark coordinates, (..., n, 2) -> (...)."""
    error = np.abs(landmarks - mean)
    # .mean's sum and division by the count, without its wrapper (it runs every step).
    return np.add.reduce(error, axis=(-2, -1)) / (error.shape[-2] * error.shape[-1])


@dataclass(frozen=True)
class EpisodeStart:
    """What :func:`start_episode` draws for one episode."""

    episode: Episode
    """Landmarks, start, prior and the per-step noise."""
    draws: dict[str, np.ndarray]
    """The sensor model's own draws by name (:meth:`SensorModel.draw`)."""
    pose_error: np.ndarray
    """The navigation error at the start (6,): position (m), then roll, pitch, yaw (rad)."""


def start_episode(
    rng: np.random.Generator, task: TaskConfig, model: SensorModel, fixed: dict[str, np.ndarray]
) -> EpisodeStart:
    """Draw one episode and the sensor model's randomness from ``rng``.

    The sensor model draws after the episode, so the 2-D part of an episode is
    the same under every model.

    Args:
        rng: The episode's generator.
        task: The task (for mixed counts: this episode's count).
        model: The sensor model.
        fixed: Parsed reset options (:func:`sim.dynamics.parse_reset_options`).

    """
    episode = sample_episode(rng, task, **fixed)
    draws = model.draw(rng, task.horizon, task.n_landmarks)
    pose = model.pose
    pose_error = pose_error_start(pose.error, draws["pose"][0]) if pose.enabled else np.zeros(6)
    return EpisodeStart(episode, draws, pose_error)


def move_robot(
    agent: np.ndarray,
    pose_error: np.ndarray,
    action: np.ndarray,
    motion_noise: np.ndarray,
    pose_draw: np.ndarray | None,
    action_scale: float,
    pose: OwnPose,
) -> tuple[np.ndarray, np.ndarray]:
    """Move the robots and advance their navigation errors by the flight time of the step.

    Args:
        agent: True positions (..., 2), metres.
        pose_error: Navigation errors (..., 6).
        action: Checked actions (..., 2), clipped to [−1, 1] here.
        motion_noise: This step's motion noise (..., 2), metres.
        pose_draw: This step's draws of the error process (..., 6); None when ``pose`` is disabled.
        action_scale: Metres per step per unit action.
        pose: The sensor model's navigation error process.

    Returns:
        The new true positions and navigation errors.

    """
    moved = move(agent, action, action_scale, motion_noise)
    if pose.enabled:
        step = moved - agent
        # np.linalg.norm(step, axis=-1) of a float array: the same squares, sum and square root, without its wrapper.
        dt = pose.durations(np.sqrt(np.add.reduce(step * step, axis=-1)))
        pose_error = pose_error_advance(pose_error, dt, pose.error, pose_draw)
    return moved, pose_error


def sense(
    model: SensorModel,
    agent: np.ndarray,
    landmarks: np.ndarray,
    noise: np.ndarray,
    draws: dict[str, np.ndarray],
    pose_error: np.ndarray,
) -> Reading:
    """The sensor model's reading from the true positions ``agent`` (:meth:`SensorModel.sense`).

    ``draws`` holds this step's slice of every draw but the navigation error's,
    which :func:`move_robot` consumes.
    """
    slots = np.arange(landmarks.shape[-2])
    return model.sense(agent, landmarks, noise, draws, pose_error, slots)


def step_draws(draws: dict[str, np.ndarray], index: Any) -> dict[str, np.ndarray]:
    """The sensor draws of one step: ``draws[name][index]`` of every draw but ``"pose"``."""
    return {name: values[index] for name, values in draws.items() if name != "pose"}


@dataclass(frozen=True)
class Belief:
    """The robot's belief over the landmarks and its sensed information (leading dimensions first)."""

    mean: np.ndarray
    """Estimates μ (..., n, 2), metres."""
    info: np.ndarray
    """Information diagonals Y (..., n, 2), 1/m²: the policy's state and the reward's."""
    sensed_info: np.ndarray
    """Yₛ (..., n, 2): Y₀ plus M = I / σ² per landmark actually measured (docs/METHOD.md §4)."""
    measured_info: np.ndarray
    """Y₀ plus I / V per detection with its own V (..., n, 2)."""


@dataclass(frozen=True)
class BeliefStep:
    """One step's outcome: the new belief and what the step gained."""

    belief: Belief
    gains: np.ndarray
    """Per-landmark log-det gains of Y (..., n): the soft-FoV reward terms."""
    reward: np.ndarray
    """The reward (...): the sum of ``gains``, plus the task's ``sensed_info_weight`` times ``measured_reward``."""
    sensed_gains: np.ndarray
    """Per-landmark log-det gains of Yₛ (..., n) (0 where not measured)."""
    sensed_reward: np.ndarray
    """Their sum (...)."""
    measured_gains: np.ndarray
    """Per-landmark log-det gains of the I / V information (..., n)."""
    measured_reward: np.ndarray
    """Their sum (...)."""
    variance: np.ndarray | None
    """The reading's per-axis V as (..., n, 1) (None: σ²)."""


def reward_terms(step: BeliefStep, sensed_info_weight: float = 0.0) -> dict[str, float]:
    """One robot's reward by name; the terms sum to ``step.reward`` (one robot: ``step.gains`` of shape (n,)).

    ``landmark_<j>`` is the soft-FoV gain of landmark j; with a ``sensed_info_weight``,
    ``sensed_info_<j>`` is that weight times landmark j's sensed-information gain.
    """
    terms = dict(zip(_term_keys("landmark", len(step.gains)), step.gains.tolist(), strict=True))
    if sensed_info_weight:
        weighted = (sensed_info_weight * step.measured_gains).tolist()
        terms.update(zip(_term_keys("sensed_info", len(weighted)), weighted, strict=True))
    return terms


@functools.lru_cache(maxsize=64)
def _term_keys(prefix: str, n: int) -> tuple[str, ...]:
    """The ``reward_terms`` keys ``<prefix>_0`` … of ``n`` landmarks (built once per count: every step uses them)."""
    return tuple(f"{prefix}_{j}" for j in range(n))


def update_belief(
    belief: Belief,
    reading: Reading,
    estimated_agent: np.ndarray,
    sensor: SensorConfig,
    mask: np.ndarray | None = None,
    sensed_info_weight: float = 0.0,
) -> BeliefStep:
    """Update the belief with one reading taken at ``estimated_agent`` (docs/METHOD.md §3, §4).

    Kalman mean update with each detection's V, the soft information update at the
    estimated position and the reward; then the sensed information in the paper's
    unit (M = I / σ² a detection, comparable with the reward) and with each
    detection's own V.

    Args:
        belief: The belief before the step.
        reading: What the sensor returned.
        estimated_agent: Where the robots believe they are (..., 2).
        sensor: The task's sensor (σ, the soft FoV).
        mask: Real landmark slots (..., n) when counts are padded; None: all.
        sensed_info_weight: The task's weight of the sensed information (I / V a
            detection) in the reward (:attr:`sim.config.TaskConfig.sensed_info_weight`);
            0: the paper's reward, the soft-FoV gain alone.

    """
    measured, z = reading.measured, reading.z
    var = None if reading.variance is None else np.asarray(reading.variance)[..., None]
    filtered = filter_update(estimated_agent, belief.mean, belief.info, z, measured, sensor, var, mask=mask)
    sensed = sensed_update(belief.sensed_info, measured, sensor, mask=mask)
    honest = sensed_update(belief.measured_info, measured, sensor, var, mask=mask)
    reward = np.add.reduce(filtered.gains, axis=-1)  # .sum's reduction, without its wrapper
    measured_reward = np.add.reduce(honest.gains, axis=-1)
    if sensed_info_weight:
        reward = reward + sensed_info_weight * measured_reward
    return BeliefStep(
        belief=Belief(filtered.mean, filtered.info, sensed.info, honest.info),
        gains=filtered.gains,
        reward=reward,
        sensed_gains=sensed.gains,
        sensed_reward=np.add.reduce(sensed.gains, axis=-1),
        measured_gains=honest.gains,
        measured_reward=measured_reward,
        variance=var,
    )
