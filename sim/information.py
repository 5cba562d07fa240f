"""Kalman filter and information updates, the log-det reward and the sensed information.

The information matrix of the n landmarks is block diagonal with 2×2 blocks, and
with H = I₂ and V = σ² I₂ every block stays diagonal, so it is stored as its
diagonal: an array of shape (..., n, 2). All functions broadcast over leading
batch dimensions and are pure.

Two information matrices are kept per landmark (docs/METHOD.md §3 and §4):

* Y, the paper's: it grows by (1 − Φ(d)) M at every step, with the soft field of
  view evaluated at the estimates, for every landmark (:func:`filter_update`). The
  reward is its log-det gain, and diag Y is the policy's observation.
* Yₛ, the *sensed* information: it grows by a full measurement's information only
  for the landmarks the sensor actually measured (:func:`sensed_update`). It does
  not enter the policy's observation or reward; it is what evaluations report
  beside the reward, because it moves when perception fails (a missed detection,
  occlusion, truncation at the image border) where Y cannot.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim.config import SensorConfig
from sim.fov import soft_visibility


def kalman_mean_update(
    mean: np.ndarray,
    info: np.ndarray,
    z: np.ndarray,
    measured: np.ndarray,
    meas_var: float | np.ndarray,
) -> np.ndarray:
    """Kalman mean update of the measured landmarks, with their prior information.

    K = (I₂ + V Y)⁻¹ (diagonal), μ ← μ + K (z − μ) where ``measured``.

    Args:
        mean: Estimates μ, (..., n, 2).
        info: Prior information diagonals Y, (..., n, 2), positive.
        z: Measured planar positions, (..., n, 2); ignored where not measured.
        measured: Which landmarks were measured, bool (..., n).
        meas_var: Measurement noise variance per axis, m²: a scalar or an array
            broadcasting to (..., n, 2) (e.g. a calibrated per-detection V).

    Returns:
        The updated estimates, (..., n, 2).

    """
    gain = 1.0 / (1.0 + meas_var * info)
    innovation = np.where(measured[..., None], z - mean, 0.0)
    return mean + gain * innovation


def information_update(info: np.ndarray, visibility: np.ndarray, meas_info: float | np.ndarray) -> np.ndarray:
    """Differentiable-FoV information update Y ← Y + (1 − Φ(d)) M.

    Args:
        info: Information diagonals Y, (..., n, 2).
        visibility: Soft visibility 1 − Φ(d) per landmark, (..., n).
        meas_info: Diagonal of M = V⁻¹, 1/m², scalar or broadcasting to (..., n, 2).

    Returns:
        The updated information diagonals, (..., n, 2).

    """
    return info + visibility[..., None] * meas_info


def log_det(info: np.ndarray) -> np.ndarray:
    """Log det Y of the block-diagonal information matrix, (..., n, 2) -> (...)."""
    return np.log(info).sum(axis=(-2, -1))


def log_det_gain(info_before: np.ndarray, info_after: np.ndarray) -> np.ndarray:
    """Per-landmark log-det gain log det Y'^(j) − log det Y^(j), (..., n, 2) -> (..., n).

    Computed as Σ log1p(ΔY / Y) so small gains keep their precision.
    """
    return np.add.reduce(np.log1p((info_after - info_before) / info_before), axis=-1)  # .sum's reduction, unwrapped


class BeliefUpdate(NamedTuple):
    """Result of one filter step."""

    mean: np.ndarray
    """Updated estimates μ', (..., n, 2)."""
    info: np.ndarray
    """Updated information diagonals Y', (..., n, 2)."""
    visibility: np.ndarray
    """Soft visibility of each landmark at its updated estimate, (..., n)."""
    gains: np.ndarray
    """Per-landmark log-det gains; their sum over landmarks is the reward, (..., n)."""


def filter_update(
    agent: np.ndarray,
    mean: np.ndarray,
    info: np.ndarray,
    z: np.ndarray,
    measured: np.ndarray,
    sensor: SensorConfig,
    meas_var: float | np.ndarray | None = None,
    mask: np.ndarray | None = None,
) -> BeliefUpdate:
    """Steps 3-5 of one step (docs/METHOD.md §3): Kalman mean update, soft information update, reward.

    Args:
        agent: Agent positions after the move, (..., 2).
        mean: Prior estimates, (..., n, 2).
        info: Prior information diagonals, (..., n, 2).
        z: Measurements, (..., n, 2) (only read where ``measured``).
        measured: bool (..., n).
        sensor: Sensor configuration; gives V = σ² I₂ and the FoV.
        meas_var: Optional measurement variance for the mean update (m²)
            replacing σ², e.g. calibrated from a renderer.
        mask: Optional bool (..., n): which landmark slots are real. Padding
            slots (information 0) are never measured, gain nothing and stay 0.

    Returns:
        The :class:`BeliefUpdate`.

    """
    var = sensor.sigma**2 if meas_var is None else meas_var
    if mask is not None:
        measured = measured & mask
    new_mean = kalman_mean_update(mean, info, z, measured, var)
    visibility = soft_visibility(agent, new_mean, sensor)
    if mask is None:
        new_info = information_update(info, visibility, sensor.measurement_info)
        return BeliefUpdate(new_mean, new_info, visibility, log_det_gain(info, new_info))
    visibility = visibility * mask
    new_info = information_update(info, visibility, sensor.measurement_info)
    # Padding slots hold information 0; give the gain formula a stand-in there (their gain is 0).
    prior = np.where(mask[..., None], info, 1.0)
    return BeliefUpdate(new_mean, new_info, visibility, log_det_gain(prior, prior + (new_info - info)))


class SensedUpdate(NamedTuple):
    """Result of one sensed-information step."""

    info: np.ndarray
    """Updated sensed information diagonals Yₛ', (..., n, 2)."""
    gains: np.ndarray
    """Per-landmark log-det gains log det Yₛ'^(j) − log det Yₛ^(j), (..., n); 0 where not measured."""


def sensed_update(
    sensed_info: np.ndarray,
    measured: np.ndarray,
    sensor: SensorConfig,
    meas_var: float | np.ndarray | None = None,
    mask: np.ndarray | None = None,
) -> SensedUpdate:
    """The sensed information update Yₛ ← Yₛ + M_j for each landmark j actually measured.

    M_j = I₂ / V_j with the variance V_j the sensor reported for that measurement
    (the same V the Kalman mean update uses), and M = I₂ / σ² when it reports none;
    in the 2-D environment the two coincide with the M of the paper's reward. So
    Yₛ is the information the filter's measurements really carry (docs/METHOD.md §4).

    Args:
        sensed_info: Sensed information diagonals Yₛ, (..., n, 2), positive on real slots.
        measured: Which landmarks were measured this step, bool (..., n).
        sensor: Sensor configuration (gives σ).
        meas_var: Optional measurement variance per axis, m²: a scalar or an array
            broadcasting to (..., n, 2); only read where ``measured``.
        mask: Optional bool (..., n): which landmark slots are real. Padding slots
            (information 0) are never measured, gain nothing and stay 0.

    Returns:
        The :class:`SensedUpdate`.

    """
    measured = np.asarray(measured, dtype=bool)
    if mask is not None:
        measured = measured & mask
    hit = measured[..., None]
    if meas_var is None:
        added = np.where(hit, sensor.measurement_info, 0.0)
    else:
        # Unmeasured entries may carry any placeholder variance (inf, nan, 0): never divide by them.
        # The inner where broadcasts the variance to the shape of hit and it together.
        added = np.where(hit, 1.0 / np.where(hit, np.asarray(meas_var, dtype=float), 1.0), 0.0)
    new_info = sensed_info + added
    if mask is None:  # the prior is Yₛ itself, and prior + added the new Yₛ
        return SensedUpdate(new_info, log_det_gain(sensed_info, new_info))
    prior = np.where(mask[..., None], sensed_info, 1.0)
    return SensedUpdate(new_info, log_det_gain(prior, prior + added))
