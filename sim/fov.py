"""The differentiable field of view: probit, signed distances, soft visibility (docs/METHOD.md §2).

Pure numpy functions broadcasting over any leading batch dimensions. This is the
single definition of the FoV used by the 2-D environment, the vectorized
environment, the MuJoCo environment and the planners (:mod:`sim.fov_torch`
mirrors these formulas in torch for autograd and is tested against them).
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf

from sim.config import FOV_SHAPES, SensorConfig

_SQRT2 = np.sqrt(2.0)


def probit(d: np.ndarray, kappa: float, shift: float = 2.0) -> np.ndarray:
    """The paper's probit Φ(d) = ½ [1 + erf(d / (√2 κ) − shift)].

    Args:
        d: Signed distances to the FoV boundary, metres (negative inside).
        kappa: Smoothing width, metres.
        shift: Offset inside erf (the paper's 2).

    Returns:
        Φ(d) in [0, 1], same shape as ``d``.

    """
    return 0.5 * (1.0 + erf(np.asarray(d, dtype=float) / (_SQRT2 * kappa) - shift))


def sdf_disc(q: np.ndarray, radius: float) -> np.ndarray:
    """Signed distance of body-frame points ``q`` (..., 2) to a disc: ‖q‖ − r."""
    q = np.asarray(q, dtype=float)
    return np.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2) - radius


def sdf_square(q: np.ndarray, half_side: float) -> np.ndarray:
    """Signed distance of ``q`` (..., 2) to the axis-aligned square [−a, a]².

    d = ‖max(|q| − a, 0)‖ + min(max_i(|q_i| − a), 0).
    """
    excess = np.abs(np.asarray(q, dtype=float)) - half_side
    outside = np.maximum(excess, 0.0)
    inside = np.minimum(np.maximum(excess[..., 0], excess[..., 1]), 0.0)
    return np.sqrt(outside[..., 0] ** 2 + outside[..., 1] ** 2) + inside


def signed_distance(q: np.ndarray, shape: str, size: float) -> np.ndarray:
    """Signed distance to the FoV ``shape`` (``"disc"`` or ``"square"``) of ``size``."""
    if shape == "disc":
        return sdf_disc(q, size)
    if shape == "square":
        return sdf_square(q, size)
    raise ValueError(f"FoV shape must be one of {FOV_SHAPES}, got {shape!r}")


def body_frame(agent: np.ndarray, points: np.ndarray) -> np.ndarray:
    """q(x, y): landmark positions in the agent's (axis-aligned) body frame.

    Args:
        agent: Agent positions (..., 2).
        points: Points (..., n, 2); broadcast against ``agent[..., None, :]``.

    Returns:
        ``points − agent`` of shape (..., n, 2).

    """
    return np.asarray(points, dtype=float) - np.asarray(agent, dtype=float)[..., None, :]


def soft_visibility(agent: np.ndarray, points: np.ndarray, sensor: SensorConfig) -> np.ndarray:
    """1 − Φ(d(q(x, p), F)): the smooth share of a measurement each point gets.

    Args:
        agent: Agent positions (..., 2).
        points: Points, usually the landmark estimates μ, (..., n, 2).
        sensor: The sensor configuration (FoV shape, size, κ, shift).

    Returns:
        Visibility in [0, 1] of shape (..., n).

    """
    d = signed_distance(body_frame(agent, points), sensor.fov_shape, sensor.fov_size)
    return 1.0 - probit(d, sensor.kappa, sensor.probit_shift)


def in_fov(agent: np.ndarray, points: np.ndarray, sensor: SensorConfig) -> np.ndarray:
    """Hard FoV membership (d ≤ 0) of points (..., n, 2) seen from ``agent`` (..., 2)."""
    d = signed_distance(body_frame(agent, points), sensor.fov_shape, sensor.fov_size)
    return d <= 0.0
