"""The differentiable field of view in torch: :mod:`sim.fov`'s formulas, line by line, for autograd.

The planners that ascend the planning objective's gradient (iCR, the joint
exploration's gradient planner) use these; everything else uses the numpy
definition in :mod:`sim.fov`, and ``tests/test_planners.py`` checks the two agree.
"""

from __future__ import annotations

import math

import torch

from sim.config import SensorConfig

_SQRT2 = math.sqrt(2.0)
"""√2, of the probit's erf argument."""


def probit_torch(d: torch.Tensor, kappa: float, shift: float) -> torch.Tensor:
    """Torch form of :func:`sim.fov.probit`."""
    return 0.5 * (1.0 + torch.erf(d / (_SQRT2 * kappa) - shift))


def signed_distance_torch(q: torch.Tensor, shape: str, size: float) -> torch.Tensor:
    """Torch form of :func:`sim.fov.signed_distance` (disc and square)."""
    if shape == "disc":
        # vector_norm's gradient at q = 0 is 0 (not NaN), so a landmark under the agent is harmless.
        return torch.linalg.vector_norm(q, dim=-1) - size
    if shape == "square":
        excess = q.abs() - size
        outside = torch.linalg.vector_norm(excess.clamp(min=0.0), dim=-1)
        inside = torch.maximum(excess[..., 0], excess[..., 1]).clamp(max=0.0)
        return outside + inside
    raise ValueError(f"FoV shape must be 'disc' or 'square', got {shape!r}")


def soft_visibility_torch(agent: torch.Tensor, points: torch.Tensor, sensor: SensorConfig) -> torch.Tensor:
    """Torch form of :func:`sim.fov.soft_visibility`: agent (..., 2), points (..., n, 2) -> (..., n)."""
    d = signed_distance_torch(points - agent[..., None, :], sensor.fov_shape, sensor.fov_size)
    return 1.0 - probit_torch(d, sensor.kappa, sensor.probit_shift)
