"""Landmark detection in the RGB image, with no ground-truth ids.

A classical detector for objects on a ground of one dominant colour (grass):

1. foreground: a pixel is an object where its chromaticity (r, g) = (R, G) / (R + G + B)
   differs from the ground's, or its brightness is far from the ground's; the
   ground colour is the image's per-channel median (the ground covers most of
   the footprint);
2. blobs: morphological opening removes single-pixel specks, 8-connected
   components (OpenCV) are the candidate objects, kept within an area range;
3. association: the current landmark estimates are projected into the image
   with the drone's estimated pose, and blobs are assigned to landmarks by the
   Hungarian algorithm (``scipy.optimize.linear_sum_assignment``) on the pixel
   distance between blob centroid and projected estimate, each landmark
   accepting blobs only within its gate (a few σ of the estimate's
   uncertainty, in pixels, and at least ``gate_min_px``); with an appearance
   gate, also only blobs whose mean chromaticity lies near the landmark's known
   colour (a detector that knows which object each landmark is, so a distractor
   of another colour, or a neighbour of another object, is never taken for it).

The result is a label image in the segmentation format (landmark id per pixel,
:data:`~perception.detection.BACKGROUND` elsewhere), so back-projection and the
truncation/occlusion rules downstream are the same for every segmentation source.
Touching objects merge into one blob (then at most one of them is measured);
a wrong association puts a measurement on the wrong landmark, as it would in
the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from perception.camera import CameraPose, Intrinsics, project
from perception.detection import BACKGROUND

_UNGATED = 1e9


@dataclass(frozen=True)
class RGBDetectorConfig:
    """Settings of the RGB detector.

    Attributes:
        chroma_threshold: Chromaticity distance from the ground that marks an
            object pixel (the rendered grass sits at (0.33, 0.39); the library's
            grey rock at (0.34, 0.34), the least distinct object, is 0.05 away).
        brightness_ratio: An object pixel is also one brighter than this times
            the ground or darker than the ground over it (the checker's two
            tones differ by 15%).
        open_iterations: Morphological opening (3×3) iterations.
        min_area_px: Smallest blob kept, pixels.
        max_area_px: Largest blob kept, pixels (larger ones are ground, shadow
            or merged clutter).
        gate_sigmas: Gate radius in σ of the estimate's uncertainty.
        gate_min_px: Smallest gate radius, pixels.
        rgb_noise_std: Camera read noise added before detection, 8-bit DN (a
            small-sensor CMOS camera in daylight: 1–3 DN).
        appearance_gate: Largest chromaticity distance between a blob's mean
            colour and a landmark's known colour (its signature) for the blob to
            be associated to it; 0 (default): off, position only. Left out of the
            ``repr`` at its default, so the fingerprints of the presets that
            predate it (sim.sensor_model.fingerprint) stay what they were.

    """

    chroma_threshold: float = 0.03
    brightness_ratio: float = 1.35
    open_iterations: int = 1
    min_area_px: int = 10
    max_area_px: int = 2500
    gate_sigmas: float = 3.0
    gate_min_px: float = 10.0
    rgb_noise_std: float = 2.0
    appearance_gate: float = 0.0

    def __repr__(self) -> str:
        shown = [f"{f}={getattr(self, f)!r}" for f in self.__dataclass_fields__ if f != "appearance_gate"]
        if self.appearance_gate != 0.0:
            shown.append(f"appearance_gate={self.appearance_gate!r}")
        return f"{type(self).__name__}({', '.join(shown)})"

    def __post_init__(self) -> None:
        for name in ("chroma_threshold", "gate_sigmas", "gate_min_px", "rgb_noise_std", "appearance_gate"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"RGBDetectorConfig.{name} must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.brightness_ratio) and self.brightness_ratio > 1):
            raise ValueError(f"RGBDetectorConfig.brightness_ratio must be > 1, got {self.brightness_ratio!r}")
        for name in ("open_iterations", "min_area_px", "max_area_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"RGBDetectorConfig.{name} must be an integer >= 0, got {value!r}")
        if self.max_area_px < max(self.min_area_px, 1):
            raise ValueError(
                f"RGBDetectorConfig.max_area_px ({self.max_area_px}) must be >= min_area_px ({self.min_area_px})"
            )


@dataclass(frozen=True)
class Blobs:
    """Candidate objects found in an image.

    Attributes:
        labels: Blob index per pixel (H, W), int32; −1 where none.
        centroids: Blob centroids (m, 2) as (u, v) image coordinates, pixels.
        areas: Blob areas (m,), pixels.

    """

    labels: np.ndarray
    centroids: np.ndarray
    areas: np.ndarray


def add_rgb_noise(rgb: np.ndarray, std: float, rng: np.random.Generator) -> np.ndarray:
    """8-bit image with Gaussian read noise of ``std`` DN (rounded, clipped to [0, 255])."""
    if std <= 0:
        return np.asarray(rgb, dtype=np.uint8)
    noisy = np.asarray(rgb, dtype=np.float32) + std * rng.standard_normal(np.shape(rgb), dtype=np.float32)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def foreground_mask(rgb: np.ndarray, config: RGBDetectorConfig) -> np.ndarray:
    """Object pixels of an (H, W, 3) RGB image against its dominant ground colour, bool (H, W).

    Raises:
        ValueError: For an image that is not (H, W, 3).

    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) RGB image, got shape {rgb.shape}")
    img = rgb.astype(np.float32) + 1.0  # +1: black pixels keep a defined chromaticity
    total = img.sum(axis=2)
    chroma = img[..., :2] / total[..., None]
    ground = np.median(img[::3, ::3].reshape(-1, 3), axis=0)  # a ninth of the pixels is plenty for the mode
    ground_total = float(ground.sum())
    ground_chroma = ground[:2] / ground_total
    dist = np.linalg.norm(chroma - ground_chroma, axis=2)
    ratio = total / ground_total
    r = config.brightness_ratio
    return (dist > config.chroma_threshold) | (ratio > r) | (ratio < 1.0 / r)


def find_blobs(mask: np.ndarray, config: RGBDetectorConfig) -> Blobs:
    """Connected components of a foreground mask after opening, within the area limits."""
    m = np.asarray(mask, dtype=np.uint8)
    if config.open_iterations:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8), iterations=config.open_iterations)
    n, comp, stats, cents = cv2.connectedComponentsWithStats(m, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.nonzero((areas >= config.min_area_px) & (areas <= config.max_area_px))[0]
    remap = np.full(n, -1, dtype=np.int32)
    remap[keep + 1] = np.arange(len(keep), dtype=np.int32)
    # OpenCV's centroids are of pixel indices; +0.5 gives image coordinates of pixel centres.
    return Blobs(remap[comp], cents[1:][keep] + 0.5, areas[keep].astype(np.int64))


def project_estimates(means: np.ndarray, intr: Intrinsics, pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
    """Image coordinates (n, 2) of the landmark estimates on the ground, and whether each is in front (n,)."""
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    uv, depth = project(np.c_[means, np.zeros(len(means))], intr, pose)
    return uv, depth > 0


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """(r, g) = (R, G) / (R + G + B) per pixel of an 8-bit image (offset by 1: black has one too), (..., 2)."""
    img = np.asarray(rgb, dtype=np.float32) + 1.0
    return img[..., :2] / img.sum(axis=-1, keepdims=True)


def signature_of(rgba: np.ndarray) -> np.ndarray:
    """The chromaticity (r, g) of material colours (..., 3 or 4) in [0, 1], as rendered in white light."""
    return chromaticity(np.clip(np.asarray(rgba, dtype=float)[..., :3], 0.0, 1.0) * 255.0)


def blob_chromaticity(rgb: np.ndarray, blobs: Blobs) -> np.ndarray:
    """Mean chromaticity of each blob's pixels, (m, 2)."""
    m = len(blobs.areas)
    inside = blobs.labels >= 0
    chroma = chromaticity(rgb)[inside]
    ids = blobs.labels[inside]
    count = np.maximum(np.bincount(ids, minlength=m), 1)
    return np.stack([np.bincount(ids, weights=chroma[:, k], minlength=m) / count for k in range(2)], axis=1)


def associate(
    blob_uv: np.ndarray,
    predicted_uv: np.ndarray,
    gate_px: np.ndarray | float,
    compatible: np.ndarray | None = None,
) -> np.ndarray:
    """Gated Hungarian assignment of blobs to landmarks.

    Args:
        blob_uv: Blob centroids (m, 2), pixels.
        predicted_uv: Projected landmark estimates (n, 2), pixels (NaN: not predictable).
        gate_px: Gate radius per landmark (n,) or one for all, pixels.
        compatible: Which blob may be which landmark (m, n), bool (the appearance
            gate); None: every pair.

    Returns:
        Landmark id of each blob (m,), −1 where unassigned; each landmark gets at
        most one blob, and only within its gate.

    """
    blob_uv = np.asarray(blob_uv, dtype=float).reshape(-1, 2)
    predicted_uv = np.asarray(predicted_uv, dtype=float).reshape(-1, 2)
    out = np.full(len(blob_uv), -1, dtype=np.int64)
    if len(blob_uv) == 0 or len(predicted_uv) == 0:
        return out
    gate = np.broadcast_to(np.asarray(gate_px, dtype=float), (len(predicted_uv),))
    dist = np.linalg.norm(blob_uv[:, None, :] - predicted_uv[None, :, :], axis=2)
    allowed = np.isfinite(dist) & (dist <= gate[None, :])
    if compatible is not None:
        allowed &= np.asarray(compatible, dtype=bool)
    cost = np.where(allowed, dist, _UNGATED)
    rows, cols = linear_sum_assignment(cost)
    ok = allowed[rows, cols]
    out[rows[ok]] = cols[ok]
    return out


def detect_rgb(
    rgb: np.ndarray,
    means: np.ndarray,
    mean_std: np.ndarray | float,
    intr: Intrinsics,
    pose: CameraPose,
    config: RGBDetectorConfig,
    rng: np.random.Generator,
    signatures: np.ndarray | None = None,
) -> np.ndarray:
    """Landmark label image from the RGB image and the current estimates.

    Args:
        rgb: Rendered image (H, W, 3), uint8.
        means: Current landmark estimates (n, 2), metres.
        mean_std: σ of each estimate (n,) or one for all, metres (for the gate;
            add the pose estimate's horizontal σ in quadrature where it matters).
        intr: Intrinsics.
        pose: The drone's estimated camera pose.
        config: Detector settings.
        rng: The random generator (camera noise).
        signatures: Each landmark's known chromaticity (n, 2) (:func:`signature_of`),
            for ``config.appearance_gate``; None: no appearance gate.

    Returns:
        Labels (H, W), int32: landmark id of the blob a pixel belongs to,
        :data:`BACKGROUND` elsewhere.

    """
    noisy = add_rgb_noise(rgb, config.rgb_noise_std, rng)
    blobs = find_blobs(foreground_mask(noisy, config), config)
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    labels = np.full(blobs.labels.shape, BACKGROUND, dtype=np.int32)
    if len(blobs.areas) == 0 or len(means) == 0:
        return labels
    uv, front = project_estimates(means, intr, pose)
    uv[~front] = np.nan
    height = max(float(pose.position[2]), 1e-6)  # ground distance at the nadir
    std = np.broadcast_to(np.asarray(mean_std, dtype=float), (len(means),))
    gate = np.maximum(config.gate_min_px, config.gate_sigmas * std * intr.fx / height)
    compatible = None
    if config.appearance_gate > 0 and signatures is not None:
        sig = np.asarray(signatures, dtype=float).reshape(-1, 2)
        dist = np.linalg.norm(blob_chromaticity(noisy, blobs)[:, None, :] - sig[None, :, :], axis=2)
        compatible = dist <= config.appearance_gate
    ids = associate(blobs.centroids, uv, gate, compatible)
    lut = np.append(ids, BACKGROUND).astype(np.int32)  # blob −1 -> the last entry, background
    return lut[blobs.labels]
