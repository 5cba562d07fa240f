"""The observation layout ``s = [x, diag(Y), μ]`` (docs/METHOD.md §3), defined once.

An observation of n landmarks is a flat vector of ``2 + 4n`` numbers: the agent
position (2), then the diagonal of each landmark's information matrix as
(Y_xx, Y_yy) pairs landmark by landmark (2n), then each landmark's estimate as
(x, y) pairs (2n). Every producer (environments, padding) and consumer (networks,
planners, tests) goes through the functions here; they slice with ``...`` and
``reshape`` only, so they serve numpy arrays and torch tensors alike.

Padding (mixed landmark counts in one model) fills the extra slots with
information 0 and mean 0. No real landmark has information 0 (it starts positive
and only grows), so ``information == 0`` marks a padding slot.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

AGENT_DIM = 2
"""Numbers of the agent part (its planar position)."""
PER_LANDMARK = 4
"""Numbers per landmark: 2 of diag(Y) and 2 of μ."""


class ObservationParts(NamedTuple):
    """The three parts of an observation, batch dimensions kept in front."""

    agent: Any
    """Agent position, (..., 2)."""
    info: Any
    """Diagonal of the information, (..., n, 2)."""
    mean: Any
    """Landmark estimates, (..., n, 2)."""


def observation_size(n_landmarks: int) -> int:
    """Length of the observation vector for ``n_landmarks`` landmarks."""
    return AGENT_DIM + PER_LANDMARK * n_landmarks


def landmark_count(obs_dim: int) -> int:
    """Number of landmarks in an observation of size ``obs_dim`` = 2 + 4n.

    Raises:
        ValueError: If ``obs_dim`` is not of that form with n ≥ 1.

    """
    if obs_dim < observation_size(1) or (obs_dim - AGENT_DIM) % PER_LANDMARK:
        raise ValueError(f"observation size must be 2 + 4n with n >= 1, got {obs_dim}")
    return (obs_dim - AGENT_DIM) // PER_LANDMARK


def info_slice(n_landmarks: int) -> slice:
    """Where diag(Y) lies in the observation vector."""
    return slice(AGENT_DIM, AGENT_DIM + 2 * n_landmarks)


def mean_slice(n_landmarks: int) -> slice:
    """Where μ lies in the observation vector."""
    return slice(AGENT_DIM + 2 * n_landmarks, observation_size(n_landmarks))


def build(agent: np.ndarray, info: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Assemble float32 observations from ``agent`` (..., 2), ``info`` and ``mean`` (..., n, 2)."""
    lead = agent.shape[:-1]
    # Cast while concatenating: each value rounds to float32 as astype would, with no float64 copy between.
    return np.concatenate([agent, info.reshape(*lead, -1), mean.reshape(*lead, -1)], axis=-1, dtype=np.float32)


def split(obs: Any) -> ObservationParts:
    """Inverse of :func:`build` for a numpy array or a torch tensor, (..., 2 + 4n)."""
    n = landmark_count(obs.shape[-1])
    lead = tuple(obs.shape[:-1])
    return ObservationParts(
        obs[..., :AGENT_DIM],
        obs[..., info_slice(n)].reshape(*lead, n, 2),
        obs[..., mean_slice(n)].reshape(*lead, n, 2),
    )


def pad(obs: np.ndarray, n_max: int) -> np.ndarray:
    """Pad observations of n landmarks to ``n_max`` slots (information 0, mean 0: masked out).

    Raises:
        ValueError: If the observations hold more than ``n_max`` landmarks.

    """
    obs = np.asarray(obs, dtype=np.float32)
    parts = split(obs)
    n = parts.info.shape[-2]
    if n > n_max:
        raise ValueError(f"cannot pad observations of {n} landmarks to {n_max} slots")
    if n == n_max:
        return obs
    lead = obs.shape[:-1]
    info = np.zeros((*lead, n_max, 2), np.float32)
    mean = np.zeros((*lead, n_max, 2), np.float32)
    info[..., :n, :] = parts.info
    mean[..., :n, :] = parts.mean
    return build(parts.agent, info, mean)


def padding_mask(info: Any) -> Any:
    """True for the real landmarks of ``info`` (..., n, 2), False for padding slots."""
    return info[..., 0] > 0
