"""Motion, episode sampling and the validation of actions and reset options (the sensors: :mod:`sim.sensor_model`).

The observation layout lives in :mod:`sim.observation`.

Pure functions over batches (leading dimensions). All randomness of an episode is
drawn at reset from the episode's generator in one fixed order (landmarks, agent,
initial estimates, measurement noise, motion noise), so that a single environment
and the batched one give identical episodes for the same seed, and stepping needs
no generator at all.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.config import TaskConfig


def move(agent: np.ndarray, action: np.ndarray, action_scale: float, noise: np.ndarray) -> np.ndarray:
    """X' = x + scale · a + w: the single-integrator motion (docs/METHOD.md §1).

    Args:
        agent: Positions (..., 2).
        action: Actions (..., 2); clipped to [−1, 1].
        action_scale: Metres per step per unit action.
        noise: Motion noise already scaled to metres, (..., 2) (zeros to disable).

    """
    # np.minimum(np.maximum(·)): np.clip's values (finite bounds), without its Python-level wrapper.
    return agent + action_scale * np.minimum(np.maximum(action, -1.0), 1.0) + noise


@dataclass
class Episode:
    """Everything an episode needs, sampled at reset.

    Attributes:
        landmarks: True landmark positions (n, 2), metres.
        agent: Start position (2,), metres.
        mean: Initial estimates μ₀ (n, 2), metres.
        info: Initial information diagonals Y₀ (n, 2), 1/m².
        meas_noise: Measurement noise per step (horizon, n, 2), metres.
        motion_noise: Motion noise per step (horizon, 2), metres.

    """

    landmarks: np.ndarray
    agent: np.ndarray
    mean: np.ndarray
    info: np.ndarray
    meas_noise: np.ndarray
    motion_noise: np.ndarray


def check_action(action: Any) -> np.ndarray:
    """Validate an action: two finite real numbers (values outside [−1, 1] are clipped).

    Strings and booleans are refused, even numeric ones (``"0.5"``); a numeric numpy
    array, what a policy returns, takes the fast path of :func:`as_numbers`.

    Raises:
        ValueError: For a non-number, a shape other than (2,) or a non-finite entry.

    """
    arr = as_numbers(action, "action")
    if arr.shape != (2,):
        raise ValueError(f"action must have shape (2,), got {arr.shape}")
    first, second = arr.tolist()  # two Python floats: math.isfinite costs less than a NumPy reduction
    if not (math.isfinite(first) and math.isfinite(second)):
        raise ValueError(f"action must be finite, got {arr.tolist()}; allowed: two numbers in [-1, 1]")
    return arr


def check_actions(actions: object, num_envs: int) -> np.ndarray:
    """Validate the actions of ``num_envs`` environments: real numbers, finite, ``num_envs`` × 2.

    Strings and booleans are refused as in the single environment
    (:func:`check_action`); a numeric numpy array takes the fast path.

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


def as_numbers(value: object, what: str) -> np.ndarray:
    """``value`` as a float array, refusing anything but real numbers (strings and bools included).

    ``np.asarray(["1", "2"], dtype=float)`` would quietly parse strings and
    ``np.asarray([True, 2.0])`` turn a bool into 1.0; this does neither. A numeric numpy
    array (the hot path: actions of a policy) is only converted.

    Raises:
        ValueError: Naming ``what`` for a non-numeric entry or a ragged nesting.

    """
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        return value.astype(float)
    try:
        arr = np.asarray(value)
    except ValueError:  # ragged nesting
        raise ValueError(f"{what} must be an array of numbers, got {value!r}") from None
    if arr.dtype.kind == "O" or (arr.dtype.kind in "iuf" and not isinstance(value, np.ndarray)):
        # Nested Python sequences: every entry must be a real number itself, not a bool or a string.
        flat = np.asarray(value, dtype=object).ravel().tolist()
        if not all(isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in flat):
            raise ValueError(f"{what} must hold numbers only (no strings or booleans), got {value!r}")
    elif arr.dtype.kind not in "iuf":
        kind = {"U": "strings", "S": "strings", "b": "booleans"}.get(arr.dtype.kind, f"{arr.dtype.name} values")
        raise ValueError(f"{what} must hold numbers only (not {kind}), got {value!r}")
    return arr.astype(float)


def initial_info_array(value: object, n: int) -> np.ndarray:
    """Initial information as (n, 2) from a scalar, per-landmark (n,) or (n, 2) value.

    Raises:
        ValueError: For a wrong shape, a non-numeric entry, or a non-positive or non-finite entry.

    """
    arr = as_numbers(value, "initial information")
    if arr.ndim == 0:
        arr = np.full((n, 2), float(arr))
    elif arr.shape == (n,):
        arr = np.repeat(arr[:, None], 2, axis=1)
    elif arr.shape != (n, 2):
        raise ValueError(
            f"initial information must be a scalar, a list of {n} values or an {n}x2 array, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError("initial information must be finite and > 0 for every landmark")
    return arr


def as_points(
    value: object, n: int | None, what: str, limit: float | None = None, limit_name: str = "the task's reset limits"
) -> np.ndarray:
    """Validate a (n, 2) array of finite planar points; ``n=None`` accepts any n >= 1.

    Args:
        value: The points.
        n: Required count, or None.
        what: Name for the messages.
        limit: If given, every coordinate must lie in [−limit, limit] (metres).
        limit_name: What ``limit`` is, for the message.

    Raises:
        ValueError: For non-numbers, a wrong shape, non-finite entries or a coordinate beyond ``limit``.

    """
    arr = as_numbers(value, what)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1 or (n is not None and arr.shape[0] != n):
        want = f"{n}x2" if n is not None else "Nx2 (N >= 1)"
        raise ValueError(f"{what} must be an {want} array of [x, y] pairs, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite")
    if limit is not None and np.abs(arr).max() > limit:
        raise ValueError(
            f"{what} must lie in [-{limit:g}, {limit:g}] m per coordinate ({limit_name}), got {np.abs(arr).max():g}"
        )
    return arr


RESET_OPTIONS = ("agent", "info", "landmarks")
"""Keys ``reset(options=...)`` accepts to fix parts of an episode."""


AGENT_LIMIT_NAME = "the env's reset limit of the agent, TaskConfig.reset_limits"
"""How messages name the agent's allowed range."""

LANDMARK_LIMIT_NAME = "the env's reset limit of the landmarks, TaskConfig.reset_limits"
"""How messages name the landmarks' allowed range."""


def parse_reset_options(options: dict, task: TaskConfig, what: str = "options") -> dict[str, np.ndarray]:
    """Validate ``reset`` options into keyword arguments of :func:`sample_episode`.

    Episode files go through this same check before a run (:mod:`policies.episodes`),
    so an episode the file check accepts is one ``reset`` accepts.

    Args:
        options: ``{"landmarks": n×2, "agent": [x, y], "info": scalar | n | n×2}``, any subset.
        task: The environment's task: gives n and the allowed ranges of the positions
            (:meth:`TaskConfig.reset_limits`), which keep every observation of the
            episode inside the observation space.
        what: How messages name ``options`` (``"options['agent'] must ..."``).

    Raises:
        ValueError: For an unknown key, a value of the wrong shape or type, or a position out of range.

    """
    if not isinstance(options, dict):
        raise ValueError(f"reset {what} must be a dict, got {type(options).__name__}")
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset {what} {sorted(unknown)}; allowed: {list(RESET_OPTIONS)}")
    n = task.n_landmarks
    agent_limit, landmark_limit = task.reset_limits()
    fixed: dict[str, np.ndarray] = {}
    if "landmarks" in options:
        name = f"{what}['landmarks']"
        fixed["landmarks"] = as_points(options["landmarks"], n, name, landmark_limit, LANDMARK_LIMIT_NAME)
    if "agent" in options:
        name = f"{what}['agent']"
        agent = as_numbers(options["agent"], name)
        if agent.shape != (2,):
            raise ValueError(f"{name} must be [x, y], got shape {agent.shape}")
        fixed["agent"] = as_points(agent[None], 1, name, agent_limit, AGENT_LIMIT_NAME)[0]
    if "info" in options:
        fixed["info"] = initial_info_array(options["info"], n)
    return fixed


def sample_episode(
    rng: np.random.Generator,
    task: TaskConfig,
    landmarks: np.ndarray | None = None,
    agent: np.ndarray | None = None,
    info: np.ndarray | None = None,
) -> Episode:
    """Draw one episode of ``task`` (the distributions of docs/METHOD.md §1), optionally fixing parts.

    Args:
        rng: The episode's generator.
        task: Task configuration.
        landmarks: Fixed true landmarks (n, 2), or None to draw them uniform in
            [−bound, bound]².
        agent: Fixed start (2,), or None to draw it uniform in [−a, a]².
        info: Initial information (n, 2), or None for ``task.init_info``.

    Returns:
        The :class:`Episode`; the initial estimates are μ₀ ~ N(y, σ² I₂).

    """
    n, sigma = task.n_landmarks, task.sensor.sigma
    if landmarks is None:
        landmarks = rng.uniform(-task.bound, task.bound, size=(n, 2))
    if agent is None:
        agent = rng.uniform(-task.agent_start_bound, task.agent_start_bound, size=2)
    mean = landmarks + sigma * rng.standard_normal((n, 2))
    meas_noise = sigma * rng.standard_normal((task.horizon, n, 2))
    motion_noise = task.motion_noise * rng.standard_normal((task.horizon, 2))
    if info is None:
        info = initial_info_array(task.init_info, n)
        if task.high_info_prob > 0 and rng.random() < task.high_info_prob:
            info[rng.integers(n)] = task.high_info
    return Episode(
        np.array(landmarks, dtype=float),
        np.array(agent, dtype=float),
        mean,
        np.array(info, dtype=float),
        meas_noise,
        motion_noise,
    )
