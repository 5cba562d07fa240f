"""Landmark detection in the RGB image, with no ground-truth ids.

A classical detector for objects on a ground of one dominant colour (grass):

1. foreground: a pixel is an object where its chromaticity (r, g) = (R, G) / (R + G + B)
   differs from the ground's, or its brightness is far from the ground's; the
   ground colour is the image's per-channel median (the ground covers most of
   the footprint);
2. blobs: morphological opening removes single-pixel specks, 8-connected
   components (OpenCV) are the candidate objects, kept within an area range;
3. association: each blob centroid's ray is cut with the ground at the drone's
   estimated pose, and the ground points are assigned to the predicted
   landmarks by joint compatibility (:mod:`perception.association`), so a
   navigation bias shared by the whole view does not swap landmarks.

The result is a label image in the segmentation format (landmark id per pixel,
:data:`~perception.detection.BACKGROUND` elsewhere), so back-projection and the
truncation/occlusion rules downstream are the same for every segmentation source.
Touching objects merge into one blob; where the detector is told the objects'
sizes (:class:`~perception.association.Silhouettes`), a blob larger than its
landmark's object can appear is left unmeasured, else one of them is measured
at a centre between the two;
a wrong association puts a measurement on the wrong landmark, as it would in
the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from perception.association import AssociationConfig, LandmarkPrediction, Silhouettes, associate
from perception.camera import CameraPose, Intrinsics
from perception.detection import BACKGROUND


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
        association: How blobs are assigned to landmarks.
        rendered_saturation: How far an object's rendered chromaticity lies from
            grey relative to its material colour's (white ambient and specular
            light desaturate it: 0.74–0.90 over the library objects rendered at
            ``harsh``), the detector's model of what each landmark looks like.
        rgb_noise_std: Camera read noise added before detection, 8-bit DN (a
            small-sensor CMOS camera in daylight: 1–3 DN).
        max_silhouette_ratio: A blob given to a landmark whose area exceeds
            this times the most pixels that landmark's object can fill where the
            blob lies (:class:`~perception.association.Silhouettes`) is two
            touching objects merged and is not measured. Over 100 held-out
            episodes at ``harsh`` (5 and 8 landmarks, 1600 full views of lone
            objects) a lone object's blob reached at most 0.98 times its
            silhouette, and blobs merged with a neighbour 1.15–1.60 (those whose
            centre lay 0.15–0.25 m off: 1.30 and more).

    """

    chroma_threshold: float = 0.03
    brightness_ratio: float = 1.35
    open_iterations: int = 1
    min_area_px: int = 10
    max_area_px: int = 2500
    rgb_noise_std: float = 2.0
    association: AssociationConfig = field(default_factory=AssociationConfig)
    rendered_saturation: float = 0.8
    max_silhouette_ratio: float = 1.1

    def __post_init__(self) -> None:
        for name in ("chroma_threshold", "rgb_noise_std"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"RGBDetectorConfig.{name} must be a finite number >= 0, got {value!r}")
        if not (0.0 < self.rendered_saturation <= 1.0):
            raise ValueError(
                f"RGBDetectorConfig.rendered_saturation must be in (0, 1], got {self.rendered_saturation!r}"
            )
        if not (math.isfinite(self.max_silhouette_ratio) and self.max_silhouette_ratio > 0):
            raise ValueError(
                f"RGBDetectorConfig.max_silhouette_ratio must be a finite number > 0, got {self.max_silhouette_ratio!r}"
            )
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


def ground_points(uv: np.ndarray, intr: Intrinsics, pose: CameraPose) -> np.ndarray:
    """Where the rays of image points (m, 2) meet the ground plane z = 0, (m, 2); NaN for rays that miss it."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    rays = np.stack([(uv[:, 0] - intr.cx) / intr.fx, (uv[:, 1] - intr.cy) / intr.fy, np.ones(len(uv))], axis=1)
    world = rays @ pose.rotation.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -pose.position[2] / world[:, 2]
    points = pose.position[:2] + t[:, None] * world[:, :2]
    points[~(t > 0)] = np.nan
    return points


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """Chromaticity (r, g) = (R, G) / (R + G + B) of RGB values (..., 3), with the foreground mask's +1 offset."""
    img = np.asarray(rgb, dtype=float) + 1.0
    return img[..., :2] / img.sum(axis=-1, keepdims=True)


def expected_chromaticity(rgba: np.ndarray, config: RGBDetectorConfig) -> np.ndarray:
    """The chromaticity objects of material colours ``rgba`` (n, 4 or 3; 0–1) show when rendered, (n, 2)."""
    rgb = np.asarray(rgba, dtype=float).reshape(len(rgba), -1)[:, :3]
    material = rgb / rgb.sum(axis=1, keepdims=True)
    return 1.0 / 3.0 + config.rendered_saturation * (material[:, :2] - 1.0 / 3.0)


def blob_chromaticity(rgb: np.ndarray, blobs: Blobs) -> np.ndarray:
    """Chromaticity of each blob's mean colour, (m, 2)."""
    inside = blobs.labels >= 0
    index = blobs.labels[inside]
    pixels = np.asarray(rgb, dtype=float)[inside]
    m = len(blobs.areas)
    sums = np.stack([np.bincount(index, weights=pixels[:, c], minlength=m) for c in range(3)], axis=1)
    return chromaticity(sums / np.maximum(blobs.areas, 1)[:, None])


def drop_merged(
    ids: np.ndarray,
    areas: np.ndarray,
    points: np.ndarray,
    pose: CameraPose,
    silhouettes: Silhouettes,
    config: RGBDetectorConfig,
) -> np.ndarray:
    """``ids`` with −1 for each blob larger than its landmark's object can appear where it lies.

    Args:
        ids: The landmark each blob was given (m,), −1 for none.
        areas: The blobs' areas (m,), pixels.
        points: Their centroids' ground points in the estimated world frame (m, 2), metres.
        pose: The drone's estimated camera pose (the nadir the distances are taken from).
        silhouettes: The landmarks' silhouette bounds.
        config: Detector settings (``max_silhouette_ratio``).

    """
    ids = np.array(ids, dtype=np.int64, copy=True)
    given = np.flatnonzero(ids >= 0)
    if len(given):
        radius = np.hypot(*(points[given] - np.asarray(pose.position[:2], dtype=float)).T)
        bound = silhouettes.at(ids[given], np.nan_to_num(radius, nan=float(silhouettes.radii[-1])))
        ids[given[areas[given] > config.max_silhouette_ratio * bound]] = -1
    return ids


def detect_rgb(
    rgb: np.ndarray,
    prediction: LandmarkPrediction,
    intr: Intrinsics,
    pose: CameraPose,
    config: RGBDetectorConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Landmark label image from the RGB image and the predicted landmarks.

    Args:
        rgb: Rendered image (H, W, 3), uint8.
        prediction: The landmarks' predicted ground points and covariance in the
            estimated world frame (the bias tracker's, or independent estimates).
        intr: Intrinsics.
        pose: The drone's estimated camera pose.
        config: Detector settings.
        rng: The random generator (camera noise).

    Returns:
        Labels (H, W), int32: landmark id of the blob a pixel belongs to,
        :data:`BACKGROUND` elsewhere.

    """
    noisy = add_rgb_noise(rgb, config.rgb_noise_std, rng)
    blobs = find_blobs(foreground_mask(noisy, config), config)
    labels = np.full(blobs.labels.shape, BACKGROUND, dtype=np.int32)
    if len(blobs.areas) == 0 or len(prediction.mean) == 0:
        return labels
    ids = np.full(len(blobs.areas), -1, dtype=np.int64)
    # The largest blobs first: the search is exponential in the blobs it weighs.
    kept = np.argsort(-blobs.areas, kind="stable")[: config.association.max_blobs]
    points = ground_points(blobs.centroids[kept], intr, pose)
    chroma = blob_chromaticity(noisy, blobs)[kept] if prediction.chroma is not None else None
    ids[kept] = associate(points, config.association.centroid_std**2, prediction, config.association, chroma)
    if prediction.silhouettes is not None:
        ids[kept] = drop_merged(ids[kept], blobs.areas[kept], points, pose, prediction.silhouettes, config)
    lut = np.append(ids, BACKGROUND).astype(np.int32)  # blob −1 -> the last entry, background
    return lut[blobs.labels]
