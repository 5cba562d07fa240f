"""Depth noise model: Gaussian per pixel, as in the paper's Unity test (docs/METHOD.md §7)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthNoise:
    """Zero-mean Gaussian depth noise, independent per pixel.

    Attributes:
        std: Standard deviation at any depth, metres.
        relative_std: Extra standard deviation per metre of depth,
            dimensionless (stereo and ToF sensors get worse with range).

    """

    std: float = 0.0
    relative_std: float = 0.0

    def __post_init__(self) -> None:
        for name in ("std", "relative_std"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"DepthNoise.{name} must be a finite number >= 0, got {value!r}")

    @property
    def enabled(self) -> bool:
        """Whether any noise is added."""
        return self.std > 0 or self.relative_std > 0

    def std_at(self, depth: np.ndarray | float) -> np.ndarray:
        """Noise standard deviation at ``depth`` metres."""
        return self.std + self.relative_std * np.asarray(depth, dtype=float)


def add_depth_noise(depth: np.ndarray, standard_normal: np.ndarray, noise: DepthNoise) -> np.ndarray:
    """Noisy depth = depth + std(depth) · ε, with ε drawn by the caller.

    The caller supplies the standard normal draws so an environment can draw all
    of an episode's noise at reset (deterministic under a seed).

    Args:
        depth: Depth image (H, W), metres.
        standard_normal: Standard normal samples of the same shape.
        noise: The noise model.

    Returns:
        The noisy depth, clipped at a small positive value (a depth sensor never
        reports points behind itself).

    """
    if not noise.enabled:
        return depth
    noisy = depth + noise.std_at(depth) * standard_normal
    return np.maximum(noisy, np.finfo(np.float32).eps)
