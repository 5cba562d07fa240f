"""Stereo depth noise and invalid pixels.

An active stereo camera measures disparity d = f·B / z (focal length f in
pixels, baseline B); a disparity error σ_d (sub-pixel matching accuracy)
becomes a depth error

    σ_z = z² · σ_d / (f · B),

quadratic in range. :data:`D435_STEREO` takes the Intel RealSense D435's
baseline (50 mm) and a sub-pixel RMS of 0.08 px (Intel's D400 datasheet and its
"Tuning depth cameras for best performance" white paper quote ~0.08 px for a
well-textured scene; the datasheet's "< 2% at 2 m" bounds it). The focal length
is the rendered camera's own (``focal_px=None``): for the 100 px image of
fovy 36.87°, f = 50 / tan(18.43°) = 150 px, so σ_z = 36 · 0.08 / (150 · 0.05)
= 0.38 m at the 6 m flight altitude (the real D435 at 848 px would have
f ≈ 424 / tan(43.5°) ≈ 447 px, σ_z ≈ 0.13 m at 6 m; at 2 m, 1.4 cm = 0.7%).

Stereo matching also fails on some pixels (low texture, occlusion shadows,
specularities): a fraction of pixels is invalid. Invalid pixels carry depth 0,
the D435's own convention, and :func:`valid_depth` tells later stages to
ignore them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

D435_BASELINE = 0.050
"""Intel RealSense D435 stereo baseline, metres (datasheet)."""
D435_SUBPIXEL = 0.08
"""Sub-pixel disparity RMS of the D400 series on a textured target, pixels."""
INVALID_DEPTH = 0.0
"""Depth value of invalid pixels (RealSense convention)."""


@dataclass(frozen=True)
class StereoDepthConfig:
    """Depth noise and dropout of a stereo camera.

    Attributes:
        baseline: Stereo baseline B, metres (0 with ``subpixel_std`` 0: no stereo noise).
        subpixel_std: Disparity noise σ_d, pixels.
        focal_px: Focal length used in σ_z, pixels; None uses the image's intrinsics.
        dropout: Fraction of pixels with no depth, in [0, 1).
        constant_std: Extra range-independent Gaussian σ, metres (the ``ideal``
            sensor's 2 cm per pixel).
        max_error: Largest per-pixel error, metres: the noise is clipped to
            ±max_error (the paper's Unity code clips its N(0, 0.5²) at ±1 m); inf: none.

    """

    baseline: float = D435_BASELINE
    subpixel_std: float = D435_SUBPIXEL
    focal_px: float | None = None
    dropout: float = 0.0
    constant_std: float = 0.0
    max_error: float = math.inf

    def __post_init__(self) -> None:
        if not (isinstance(self.max_error, int | float) and self.max_error > 0) or math.isnan(self.max_error):
            raise ValueError(f"StereoDepthConfig.max_error must be > 0 metres (inf: no clip), got {self.max_error!r}")
        for name in ("baseline", "subpixel_std", "constant_std"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"StereoDepthConfig.{name} must be a finite number >= 0, got {value!r}")
        if self.subpixel_std > 0 and self.baseline <= 0:
            raise ValueError("StereoDepthConfig.baseline must be > 0 when subpixel_std > 0")
        if self.focal_px is not None and not (math.isfinite(self.focal_px) and self.focal_px > 0):
            raise ValueError(f"StereoDepthConfig.focal_px must be > 0 pixels or None, got {self.focal_px!r}")
        if not (math.isfinite(self.dropout) and 0.0 <= self.dropout < 1.0):
            raise ValueError(f"StereoDepthConfig.dropout must be a fraction in [0, 1), got {self.dropout!r}")

    def std_at(self, depth: np.ndarray | float, focal_px: float) -> np.ndarray:
        """σ_z at ``depth`` metres, metres: √(constant² + (z² σ_d / (f B))²).

        Args:
            depth: Depth(s), metres.
            focal_px: The image's focal length, pixels (overridden by ``self.focal_px``).

        """
        z = np.asarray(depth, dtype=float)
        if self.subpixel_std == 0:
            return np.full_like(z, self.constant_std)
        f = self.focal_px if self.focal_px is not None else focal_px
        stereo = z * z * (self.subpixel_std / (f * self.baseline))
        return np.sqrt(self.constant_std**2 + stereo**2) if self.constant_std else stereo


NO_DEPTH_NOISE = StereoDepthConfig(baseline=0.0, subpixel_std=0.0)
"""Perfect depth."""
IDEAL_DEPTH = StereoDepthConfig(baseline=0.0, subpixel_std=0.0, constant_std=0.02)
"""Today's sensor: 2 cm Gaussian per pixel, no dropout."""
UNITY_DEPTH = StereoDepthConfig(baseline=0.0, subpixel_std=0.0, constant_std=0.5, max_error=1.0)
"""The paper's Unity test (its public code): per-pixel N(0, 0.5²) m, clipped to ±1 m."""
D435_STEREO = StereoDepthConfig(dropout=0.02)
"""D435-like stereo noise at the rendered camera's focal length, 2% invalid pixels.

The D435 datasheet specifies a fill rate above 99% within its 0.3–3 m ideal
range on a textured target; at the 6 m flight altitude, beyond it, 2% is taken.
"""


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Mask of pixels with a usable depth (finite and > 0)."""
    depth = np.asarray(depth)
    return np.isfinite(depth) & (depth > 0)


def stereo_depth(
    depth: np.ndarray,
    config: StereoDepthConfig,
    focal_px: float,
    rng: np.random.Generator,
    where: np.ndarray | None = None,
) -> np.ndarray:
    """Noisy, partly invalid depth image from a true one.

    Args:
        depth: True depth (H, W), metres.
        config: The noise model.
        focal_px: The image's focal length, pixels.
        rng: The random generator (one normal and, with dropout, one uniform
            draw per pixel that gets noise).
        where: Pixels to corrupt, bool (H, W); None: all. Back-projection reads
            only landmark pixels, so the chain corrupts only those (the other
            pixels keep the true depth), which costs a tenth of the full image.

    Returns:
        Float32 depth (H, W): true + σ_z(true)·ε, at least a small positive
        value; :data:`INVALID_DEPTH` on dropped pixels.

    """
    depth = np.asarray(depth, dtype=np.float32)
    noisy = depth.copy()
    index = np.nonzero(np.asarray(where, dtype=bool).ravel())[0] if where is not None else slice(None)
    flat = noisy.reshape(-1)
    values = flat[index]
    if config.subpixel_std > 0 or config.constant_std > 0:
        std = config.std_at(values, focal_px).astype(np.float32)
        error = std * rng.standard_normal(values.shape, dtype=np.float32)
        if math.isfinite(config.max_error):
            np.clip(error, -config.max_error, config.max_error, out=error)
        values = values + error
        np.maximum(values, np.finfo(np.float32).eps, out=values)
    if config.dropout > 0:
        values = np.where(rng.random(values.shape, dtype=np.float32) < config.dropout, INVALID_DEPTH, values)
    flat[index] = values
    return noisy
