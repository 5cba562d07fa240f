"""Measurement covariance of the back-projected centre, calibrated from the renderer.

Beyond the paper: instead of the fixed σ of the 2-D sensor, the variance of one
detection's planar centre (per axis, m²) is modelled as

    var(k, s) = floor + noise_coef · s² / k + pixel_coef / k,

where k is the landmark's pixel count and s the depth noise std: a floor for the
shape and perspective bias, a term that averages out over the pixels for depth
noise, and one for the pixel quantization of the outline. The coefficients are
fitted by non-negative least squares to renderer samples
(``policies.experiments.variance_calibration``) and the result feeds the Kalman mean update as V.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import nnls


@dataclass(frozen=True)
class MeasurementModel:
    """Per-axis variance of a detection's planar centre.

    Attributes:
        floor: Variance independent of pixels and noise, m².
        noise_coef: Coefficient of s² / k, dimensionless (s in metres).
        pixel_coef: Coefficient of 1 / k, m² · pixels.

    """

    floor: float = 1e-4
    noise_coef: float = 0.0
    pixel_coef: float = 0.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"MeasurementModel.{name} must be a finite number >= 0, got {value!r}")
        if self.floor <= 0:
            raise ValueError("MeasurementModel.floor must be > 0 (a Kalman filter needs V > 0)")

    def variance(self, pixels: np.ndarray | float, noise_std: float) -> np.ndarray:
        """Per-axis variance, m², for pixel counts ``pixels`` (clipped at 1) and depth noise ``noise_std``."""
        k = np.maximum(np.asarray(pixels, dtype=float), 1.0)
        return self.floor + (self.noise_coef * noise_std**2 + self.pixel_coef) / k


def fit_measurement_model(
    pixels: np.ndarray, noise_std: np.ndarray, sq_error: np.ndarray, min_floor: float = 1e-6
) -> MeasurementModel:
    """Fit :class:`MeasurementModel` to calibration samples.

    Args:
        pixels: Pixel count of each sample, (m,).
        noise_std: Depth noise std of each sample, metres, (m,).
        sq_error: Squared centre error per axis of each sample, m², (m,) (the
            mean of the x and y squared errors).
        min_floor: Smallest floor returned, m² (keeps V positive).

    Returns:
        The fitted model (non-negative coefficients).

    Raises:
        ValueError: For mismatched, empty or non-finite samples.

    """
    pixels, noise_std, sq_error = (np.asarray(a, dtype=float).ravel() for a in (pixels, noise_std, sq_error))
    if not (len(pixels) == len(noise_std) == len(sq_error)) or len(pixels) < 3:
        raise ValueError("calibration needs at least 3 samples with matching pixels, noise and errors")
    if not all(np.all(np.isfinite(a)) for a in (pixels, noise_std, sq_error)) or np.any(pixels < 1):
        raise ValueError("calibration samples must be finite with pixel counts >= 1")
    design = np.stack([np.ones_like(pixels), noise_std**2 / pixels, 1.0 / pixels], axis=1)
    coef, _ = nnls(design, sq_error)
    return MeasurementModel(max(float(coef[0]), min_floor), float(coef[1]), float(coef[2]))
