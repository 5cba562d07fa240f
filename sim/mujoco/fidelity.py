"""Sensor fidelity of the MuJoCo test: the stage settings and their composition.

The MuJoCo sensor is a chain of stages, each a pure function with a frozen
config of its own module:

    flight (sim.mujoco.flight)        path, attitude from thrust, gimbal or rigid camera
    render                            true depth, segmentation, RGB
    depth (perception.depth)          stereo noise σ_z = z² σ_d / (f B), invalid pixels
    segmentation                      ground truth with boundary errors (perception.segmentation)
                                      or the RGB detector (perception.rgb_detector)
    own pose (perception.pose)        Gauss–Markov position and attitude errors
    back-projection                   perception.detection.detect_landmarks at the estimated pose
    measurement                       (z, V): V from the pixel count, the depth σ and the pose errors

:class:`FidelityConfig` holds one setting of every stage; three presets name
the settings the transfer test reports (:data:`PRESETS`). :func:`perceive`
runs the chain from the rendered images to a detection.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from perception.association import LandmarkPrediction
from perception.camera import CameraPose, Intrinsics
from perception.depth import D435_STEREO, IDEAL_DEPTH, UNITY_DEPTH, StereoDepthConfig, stereo_depth, valid_depth
from perception.detection import BACKGROUND, Detection, DetectionConfig, detect_landmarks, recentre_truncated
from perception.measurement_model import MeasurementModel
from perception.pose import (
    PERFECT_POSE,
    RTK_POSE,
    STANDARD_GNSS_POSE,
    PoseError,
    PoseErrorConfig,
    estimated_camera_pose,
)
from perception.rgb_detector import RGBDetectorConfig, detect_rgb
from perception.segmentation import (
    NO_BOUNDARY_ERRORS,
    BoundaryErrorConfig,
    mask_invalid_depth,
    perturb_boundaries,
)
from sim.mujoco.config import CALIBRATED_MEASUREMENT
from sim.mujoco.flight import CameraMountConfig, FlightConfig
from sim.sensor_model import OwnPose

PRESETS = ("ideal", "paper", "realistic", "harsh")
"""Named sensor settings: an idealized camera, the paper's Unity sensor, a good drone, a low-cost drone."""
SEGMENTATION_SOURCES = ("ground_truth", "rgb_detector")
"""Where the landmark pixels come from."""

_HOVER_JITTER_DEG = 1.0
"""Roll/pitch disturbance of a small multicopter hovering in light wind, degrees (a modelling choice)."""


IDEAL_MEASUREMENT = MeasurementModel(floor=3.07e-5)
"""Image V of the ``ideal`` chain on the views the test flies (``python -m policies.experiments.variance_calibration
--fidelity ideal``: 844 detections, RMSE 5.5 mm); the fit on uniform poses (``CALIBRATED_MEASUREMENT``,
floor 2.65·10⁻⁵ m²) is overconfident on them by about 15 % (NEES 2.67 against [1.60, 2.44] at 5 landmarks)."""
PAPER_MEASUREMENT = MeasurementModel(floor=0.25)
"""V of the ``paper`` preset: the paper's σ = 0.5 m in the Kalman gain, whatever the detection."""
PAPER_DETECTION = DetectionConfig(min_pixels=1, reject_truncated=False, reject_occluded=False, centre="mean")
"""The paper's Unity code: every landmark with pixels of its ID colour, centred at the mean of its points."""
REALISTIC_MEASUREMENT = MeasurementModel(floor=2.11e-4, noise_coef=0.0, pixel_coef=0.0301)
"""Image part of V of the ``realistic`` chain, m² per axis (pixel term at its fixed depth σ).

From ``python -m policies.experiments.variance_calibration --fidelity realistic``: 1641
detections (804 truncated) on 150 held-out random 5-landmark layouts flown by
``ppo-att-square`` with a perfect own pose; RMSE per axis 2.0 cm (full), 4.1 cm
(truncated); truncation term 6.0·10⁻⁴ m², shared part 1.6·10⁻⁴ m² (per object below).
"""
HARSH_MEASUREMENT = MeasurementModel(floor=8.00e-5, noise_coef=0.0, pixel_coef=0.0312)
"""Image part of V of the ``harsh`` chain (``python -m policies.experiments.variance_calibration --fidelity
harsh``: 1543 detections, 721 truncated, 1 gross error beyond 0.25 m left out; RMSE 1.7 cm full, 3.7 cm
truncated; truncation terms fitted on the NEES's scale, per object below, 6.2·10⁻⁴ m² pooled; shared
1.8·10⁻⁴ m²). The RGB detector leaves blobs of touching objects unmeasured
(``RGBDetectorConfig.max_silhouette_ratio``); measured, their centres between two objects were 40
gross errors and inflated every term. The ``ideal`` and ``realistic`` truncation terms are one
pooled value matching the mean squared error (their NEES holds)."""
TRUNCATED_VARIANCE_BY_OBJECT = {
    "harsh": (("barrel", 1.99e-3), ("cone", 0.0), ("crate", 0.0), ("rock", 0.0), ("tyre", 2.57e-4)),
}
"""Truncation term per library object, m² (the same calibration; the bucket takes the pooled one)."""
SHARED_VARIANCE_BY_OBJECT = {
    "ideal": (("barrel", 1.70e-5), ("cone", 4.1e-6), ("crate", 5.9e-7), ("rock", 8.2e-6), ("tyre", 1.90e-5)),
    "realistic": (("barrel", 5.62e-4), ("cone", 7.8e-5), ("crate", 1.03e-4), ("rock", 4.0e-5), ("tyre", 7.2e-5)),
    "harsh": (("barrel", 6.99e-4), ("cone", 1.27e-5), ("crate", 1.09e-4), ("rock", 2.39e-5), ("tyre", 5.01e-5)),
}
"""Shared part of the image V per library object, m² (the same calibrations; objects not seen there,
the bucket, take the preset's mean)."""

PERCEPTION_SOFTWARE = {"use_truncated": True, "depth_filter_px": 5}
"""The perception software of the realistic and harsh presets (the lever that wins back the gap, §7)."""


@dataclass(frozen=True)
class FidelityConfig:
    """One setting of every sensor stage.

    Attributes:
        name: Preset name, or ``"custom"``.
        flight: Velocity profile, limits and hover attitude disturbance.
        mount: Gimbal (with its residual) or rigid camera.
        pose: The drone's own navigation errors.
        depth: Stereo depth noise and invalid pixels.
        segmentation: One of :data:`SEGMENTATION_SOURCES`.
        boundary: Boundary errors of the ground-truth segmentation.
        detector: RGB detector settings (``segmentation="rgb_detector"``).
        detection: Pixel threshold and truncation/occlusion rules of back-projection.
        measurement: Pixel-count and depth-noise part of V (calibrated per preset,
            ``python -m policies.experiments.variance_calibration --fidelity NAME``).
        use_truncated: Measure landmarks cut by the image border too, centred from
            the visible outline and the object's known footprint
            (:func:`perception.detection.footprint_centre`) with a larger V; off,
            every landmark that touches the border is dropped (the ``ideal`` and ``paper`` chains).
        truncated_variance: What such a centre adds to V beyond the footprint's
            own spread over headings, m² per axis; the value for objects not in
            ``truncated_by_object``.
        truncated_by_object: ``(object name, m²)`` pairs: the truncation term per
            library object (a tall barrel cut by the border shows its side, a flat tyre does not).
        depth_filter_px: Side of the box filter that averages each landmark's
            depth over its own pixels before back-projection (the spatial filter
            of the RealSense SDK's post-processing, here restricted to one
            object's mask so edges are kept); 0: off.
        shared_variance: The part of the image V, m² per axis, that one
            landmark's detections share from step to step (its shape seen from
            nearby viewpoints: the hull misses the same overhang each time);
            calibrated with the rest of V, modelled as a constant bias by the
            evaluation posterior (sim.mujoco.consistency); the value for
            objects not in ``shared_by_object``.
        shared_by_object: ``(object name, m²)`` pairs: the shared part per
            library object (it depends on the shape: a barrel's differs from a crate's).
        variance_scale: Factor on the image part of V that the chain reports
            (1: the calibrated V). Consistency tests scale it to show that the
            NEES notices a wrong V (docs/METHOD.md §7).

    """

    name: str = "custom"
    flight: FlightConfig = field(default_factory=FlightConfig)
    mount: CameraMountConfig = field(default_factory=CameraMountConfig)
    pose: PoseErrorConfig = PERFECT_POSE
    depth: StereoDepthConfig = IDEAL_DEPTH
    segmentation: str = "ground_truth"
    boundary: BoundaryErrorConfig = NO_BOUNDARY_ERRORS
    detector: RGBDetectorConfig = field(default_factory=RGBDetectorConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    measurement: object = CALIBRATED_MEASUREMENT
    use_truncated: bool = False
    truncated_variance: float = 0.0
    truncated_by_object: tuple[tuple[str, float], ...] = ()
    depth_filter_px: int = 0
    shared_variance: float = 0.0
    shared_by_object: tuple[tuple[str, float], ...] = ()
    variance_scale: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.use_truncated, bool):
            raise ValueError(f"FidelityConfig.use_truncated must be a bool, got {self.use_truncated!r}")
        for name in ("shared_by_object", "truncated_by_object"):
            pairs = getattr(self, name)
            if not isinstance(pairs, tuple) or not all(
                isinstance(p, tuple) and len(p) == 2 and isinstance(p[0], str) and float(p[1]) >= 0 for p in pairs
            ):
                raise ValueError(f"FidelityConfig.{name} must be (name, m² >= 0) pairs, got {pairs!r}")
        scale = self.variance_scale
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"FidelityConfig.variance_scale must be a finite number > 0, got {scale!r}")
        for name in ("truncated_variance", "shared_variance"):
            tv = getattr(self, name)
            if isinstance(tv, bool) or not isinstance(tv, int | float) or not np.isfinite(tv) or tv < 0:
                raise ValueError(f"FidelityConfig.{name} must be a finite number >= 0 (m²), got {tv!r}")
        k = self.depth_filter_px
        if isinstance(k, bool) or not isinstance(k, int) or k < 0 or (k > 0 and k % 2 == 0):
            raise ValueError(f"FidelityConfig.depth_filter_px must be 0 or an odd number of pixels, got {k!r}")
        if self.segmentation not in SEGMENTATION_SOURCES:
            raise ValueError(
                f"unknown segmentation source {self.segmentation!r}; choose from {list(SEGMENTATION_SOURCES)}"
            )
        expected = {
            "flight": FlightConfig,
            "mount": CameraMountConfig,
            "pose": PoseErrorConfig,
            "depth": StereoDepthConfig,
            "boundary": BoundaryErrorConfig,
            "detector": RGBDetectorConfig,
            "detection": DetectionConfig,
        }
        for name, cls in expected.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"FidelityConfig.{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        if not callable(getattr(self.measurement, "variance", None)):
            raise ValueError("FidelityConfig.measurement must have a variance(pixels, noise_std) method")

    @classmethod
    def preset(cls, name: str) -> FidelityConfig:
        """One of :data:`PRESETS`.

        - ``ideal``: constant-velocity flight with a level body, perfect
          pose, 2 cm Gaussian depth noise, ground-truth segmentation, landmarks
          cut by the image border dropped.
        - ``paper``: the paper's Unity sensor (its public code): the same
          flight and pose, per-pixel depth noise N(0, 0.5²) m clipped at ±1 m,
          ID-coloured (exact) segmentation, the plain mean of the back-projected
          points as the centre, σ = 0.5 m as V.
        - ``realistic``: minimum-jerk flight within PX4's default limits with a
          1° hover disturbance, camera on a 3-axis gimbal (0.1° residual),
          RTK-GNSS + INS pose, D435-like stereo depth with 2% invalid pixels,
          ground-truth segmentation with 1 px boundary errors.
        - ``harsh``: the same flight with a rigidly mounted camera, standard
          GNSS + autopilot attitude, D435-like depth with 5% invalid pixels,
          the RGB detector with gated Hungarian association (no ids).

        Raises:
            ValueError: For an unknown name (the message lists :data:`PRESETS`).

        """
        if name == "ideal":
            return cls(
                name="ideal",
                flight=FlightConfig(profile="linear", step_duration=1.0, max_speed=1e3),
                mount=CameraMountConfig(mount="gimbal", residual_std=0.0),
                pose=PERFECT_POSE,
                depth=IDEAL_DEPTH,
                segmentation="ground_truth",
                boundary=NO_BOUNDARY_ERRORS,
                measurement=IDEAL_MEASUREMENT,
                shared_variance=9.3e-6,
                shared_by_object=SHARED_VARIANCE_BY_OBJECT["ideal"],
            )
        if name == "paper":
            # The ideal flight and pose; the Unity sensor's depth noise, detection rule and V.
            return replace(
                cls.preset("ideal"),
                name="paper",
                depth=UNITY_DEPTH,
                detection=PAPER_DETECTION,
                measurement=PAPER_MEASUREMENT,
                shared_variance=0.0,
                shared_by_object=(),
            )
        if name == "realistic":
            return cls(
                name="realistic",
                flight=FlightConfig(profile="min_jerk", attitude_jitter_std=_HOVER_JITTER_DEG),
                mount=CameraMountConfig(mount="gimbal"),
                pose=RTK_POSE,
                depth=D435_STEREO,
                segmentation="ground_truth",
                boundary=BoundaryErrorConfig(),
                measurement=REALISTIC_MEASUREMENT,
                truncated_variance=6.0e-4,
                shared_variance=1.6e-4,
                shared_by_object=SHARED_VARIANCE_BY_OBJECT["realistic"],
                **PERCEPTION_SOFTWARE,
            )
        if name == "harsh":
            return cls(
                name="harsh",
                flight=FlightConfig(profile="min_jerk", attitude_jitter_std=_HOVER_JITTER_DEG),
                mount=CameraMountConfig(mount="rigid"),
                pose=STANDARD_GNSS_POSE,
                depth=replace(D435_STEREO, dropout=0.05),
                segmentation="rgb_detector",
                boundary=NO_BOUNDARY_ERRORS,
                measurement=HARSH_MEASUREMENT,
                truncated_variance=6.21e-4,
                truncated_by_object=TRUNCATED_VARIANCE_BY_OBJECT["harsh"],
                shared_variance=1.80e-4,
                shared_by_object=SHARED_VARIANCE_BY_OBJECT["harsh"],
                **PERCEPTION_SOFTWARE,
            )
        raise ValueError(f"unknown fidelity preset {name!r}; choose from {list(PRESETS)}")

    def truncated_variance_of(self, name: str | None) -> float:
        """The truncation term for library object ``name``, m² (None or an uncalibrated name: the default)."""
        return float(dict(self.truncated_by_object).get(name, self.truncated_variance))

    def shared_variance_of(self, name: str | None) -> float:
        """The shared part of V for library object ``name``, m² (None or an uncalibrated name: the default)."""
        return float(dict(self.shared_by_object).get(name, self.shared_variance))

    def depth_std(self, altitude: float, focal_px: float) -> float:
        """Depth σ at the ground below the camera, metres."""
        return float(self.depth.std_at(altitude, focal_px))

    def measurement_variance(
        self, pixels: np.ndarray, altitude: float, focal_px: float, radius: float = 0.0
    ) -> np.ndarray:
        """Per-axis V of each detection, m².

        The calibrated image part at the depth σ, plus what the unknown pose
        errors add to a ground point (:meth:`PoseErrorConfig.planar_variance`)
        and, for a gimbal, its residual tilt levered over the altitude.

        Args:
            pixels: Pixel count of each detection.
            altitude: Camera height above the ground, metres.
            focal_px: Focal length, pixels.
            radius: Typical distance of a detection from the nadir, metres.

        """
        var = np.asarray(self.measurement.variance(pixels, self.depth_std(altitude, focal_px)), dtype=float)
        return var + self.pose_variance(altitude, radius)

    def pose_variance(self, altitude: float, radius: float = 0.0) -> float:
        """The pose part of V, m² per axis (analytic, :meth:`PoseErrorConfig.planar_variance`)."""
        extra = self.pose.planar_variance(altitude, radius)
        if self.mount.mount == "gimbal":
            extra += (altitude * np.radians(self.mount.residual_std)) ** 2
            extra -= (altitude * np.radians(self.pose.tilt_std)) ** 2  # a gimbal levels itself
        return max(extra, 0.0)


@dataclass(frozen=True)
class SensorFrame:
    """What the renderer and the flight model give the perception for one image.

    Attributes:
        depth: True depth (H, W), metres.
        labels: Ground-truth landmark ids (H, W), background −1.
        rgb: RGB image (H, W, 3), uint8 (needed by the RGB detector only).
        camera: The camera's true pose.
        commanded_rotation: For a gimbal, the rotation it was commanded to; None for a rigid mount.
        intrinsics: Intrinsics.

    """

    depth: np.ndarray
    labels: np.ndarray
    rgb: np.ndarray | None
    camera: CameraPose
    commanded_rotation: np.ndarray | None
    intrinsics: Intrinsics


def perceive(
    frame: SensorFrame,
    pose_error: PoseError,
    prediction: LandmarkPrediction,
    config: FidelityConfig,
    rng: np.random.Generator,
    reach: np.ndarray | None = None,
) -> tuple[Detection, np.ndarray, np.ndarray]:
    """Run the sensor chain on one rendered frame.

    Args:
        frame: The rendered images and the true camera pose.
        pose_error: The current navigation error.
        prediction: Where the n landmarks are expected, in the estimated world
            frame (the RGB detector's association; only its size is used otherwise).
        config: The stage settings.
        rng: The random generator (segmentation or detector noise, then depth noise).
        reach: Mean footprint extent of each landmark's object (n,), metres;
            with ``config.use_truncated`` truncated landmarks are measured only
            where it is given (else dropped).

    Returns:
        ``(detection, depth, labels)``: the detection at the estimated pose and
        the depth (noisy on landmark pixels) and labels it was made from.

    """
    intr = frame.intrinsics
    n = len(prediction.mean)
    if config.segmentation == "ground_truth" and not (np.asarray(frame.labels) != BACKGROUND).any():
        return _nothing_seen(frame, n)
    estimate = estimated_camera_pose(frame.camera, pose_error, frame.commanded_rotation)
    if config.segmentation == "ground_truth":
        labels = perturb_boundaries(frame.labels, config.boundary, rng)
    else:
        if frame.rgb is None:
            raise ValueError("the RGB detector needs the frame's RGB image")
        labels = detect_rgb(frame.rgb, prediction, intr, estimate, config.detector, rng)
    # Depth noise only where back-projection reads it (landmark pixels); the rest keeps the true depth.
    depth = stereo_depth(frame.depth, config.depth, intr.fx, rng, where=labels != BACKGROUND)
    labels = mask_invalid_depth(labels, valid_depth(depth))
    if config.depth_filter_px:
        depth = filter_landmark_depth(depth, labels, config.depth_filter_px)
    detection = config.detection
    # Truncated landmarks need their objects' footprint reach; without it they are dropped.
    use_truncated = config.use_truncated and reach is not None
    if use_truncated:
        detection = _keeping_truncated(detection)
    det = detect_landmarks(depth, labels, intr, estimate, n, detection)
    if use_truncated:
        det = recentre_truncated(det, depth, labels, intr, estimate, np.asarray(reach, dtype=float))
    return det, depth, labels


def _nothing_seen(frame: SensorFrame, n: int) -> tuple[Detection, np.ndarray, np.ndarray]:
    """What :func:`perceive` returns for ground-truth labels without a landmark pixel: no detection, no change.

    Boundary errors and depth noise touch landmark pixels only, and their draws
    for none leave the generator as it was, so the chain would return the
    images unchanged (the depth as float32) and detect nothing; the shortcut
    spares most steps of an episode, which see no landmark, its stages.
    """
    return nothing_detected(n), np.array(frame.depth, dtype=np.float32), np.array(frame.labels, copy=True)


def nothing_detected(n: int) -> Detection:
    """The detection of a frame without a landmark pixel: nothing detected, counted or flagged, centres zero."""
    zeros = np.zeros(n, dtype=bool)
    return Detection(zeros, np.zeros((n, 2)), np.zeros(n, dtype=np.int64), zeros.copy(), zeros.copy())


@functools.lru_cache(maxsize=16)
def _keeping_truncated(detection: DetectionConfig) -> DetectionConfig:
    """``detection`` with ``reject_truncated=False`` (one frozen copy per config: every step asks for it)."""
    return replace(detection, reject_truncated=False)


def filter_landmark_depth(depth: np.ndarray, labels: np.ndarray, size: int) -> np.ndarray:
    """Box-average each landmark's valid depths over its own pixels (size × size), others unchanged.

    Each landmark is filtered in its own bounding box grown by half the box
    (beyond it its masked depth is zero, as OpenCV's constant border is): the
    sums come out the same as over the whole image (tested to the bit, depths at
    float32's floor included), at the cost of the landmark's pixels only.
    """
    out = np.array(depth, dtype=np.float32, copy=True)
    fg = labels != BACKGROUND
    if not fg.any():
        return out
    half, (h, w) = size // 2, out.shape
    # Every landmark's grown box lies in the landmark pixels' bounding box grown alike: work on that window.
    fg_rows, fg_cols = np.flatnonzero(fg.any(axis=1)), np.flatnonzero(fg.any(axis=0))
    top, left = max(int(fg_rows[0]) - half, 0), max(int(fg_cols[0]) - half, 0)
    window = (slice(top, min(int(fg_rows[-1]) + half + 1, h)), slice(left, min(int(fg_cols[-1]) + half + 1, w)))
    labels, valid = labels[window], valid_depth(np.asarray(depth)[window])
    present = np.flatnonzero(np.bincount(labels[fg[window]].ravel()))
    for j in present:
        own = (labels == j) & valid
        rows, cols = np.flatnonzero(own.any(axis=1)) + top, np.flatnonzero(own.any(axis=0)) + left
        if len(rows) == 0:
            continue
        r0, r1 = max(int(rows[0]) - half, 0), min(int(rows[-1]) + half + 1, h)
        c0, c1 = max(int(cols[0]) - half, 0), min(int(cols[-1]) + half + 1, w)
        box = (slice(r0, r1), slice(c0, c1))
        mask = own[r0 - top : r1 - top, c0 - left : c1 - left].astype(np.float32)
        region = out[box]
        total = cv2.boxFilter(region * mask, -1, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT)
        count = cv2.boxFilter(mask, -1, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT)
        sel = mask > 0
        region[sel] = total[sel] / count[sel]
    return out


def own_pose(fidelity: FidelityConfig, altitude: float) -> OwnPose:
    """The navigation error process of a preset as the task sees it (the 2-D twin's and the MuJoCo env's)."""
    f = fidelity.flight
    return OwnPose(
        error=fidelity.pose,
        rigid=fidelity.mount.mount == "rigid",
        altitude=float(altitude),
        flight=(f.profile, float(f.step_duration), float(f.max_speed), float(f.max_acceleration)),
    )


def with_depth_noise(fidelity: FidelityConfig, std: float) -> FidelityConfig:
    """The preset with its range-independent depth noise σ replaced (metres, >= 0)."""
    return replace(fidelity, depth=replace(fidelity.depth, constant_std=float(std)))


def resolve_fidelity(fidelity: str | FidelityConfig | None) -> FidelityConfig:
    """A preset name or a config, as a :class:`FidelityConfig` (None: ``realistic``).

    Raises:
        ValueError: For an unknown preset name or anything else.

    """
    if fidelity is None:
        return FidelityConfig.preset("realistic")
    if isinstance(fidelity, FidelityConfig):
        return fidelity
    if isinstance(fidelity, str):
        return FidelityConfig.preset(fidelity)
    raise ValueError(f"fidelity must be a preset name {list(PRESETS)} or a FidelityConfig, got {fidelity!r}")
