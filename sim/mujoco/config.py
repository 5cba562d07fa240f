"""Frozen settings of the MuJoCo scene, camera and sensor.

The sensing geometry is chosen so that the downward camera's footprint on the
ground is the square FoV of half-side 2 m that the ``ppo-att-square`` policies
were trained with: at altitude h the half-side is h · tan(fovy / 2), so
fovy = 2 · atan(2 m / 6 m) ≈ 36.87° at the default altitude of 6 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from perception.measurement_model import MeasurementModel


@dataclass(frozen=True)
class CameraConfig:
    """The quadrotor's downward depth + segmentation camera.

    Attributes:
        altitude: Flight altitude of the camera above the ground, metres.
        footprint_half_side: Half-side of the square the camera sees on the
            ground, metres (the square FoV of the 2-D task).
        resolution: Image width and height, pixels (the paper's Unity camera: 100).

    """

    altitude: float = 6.0
    footprint_half_side: float = 2.0
    resolution: int = 100

    def __post_init__(self) -> None:
        if not (math.isfinite(self.altitude) and self.altitude > 0):
            raise ValueError(f"altitude must be > 0 metres, got {self.altitude!r}")
        if not (math.isfinite(self.footprint_half_side) and self.footprint_half_side > 0):
            raise ValueError(f"footprint_half_side must be > 0 metres, got {self.footprint_half_side!r}")
        if isinstance(self.resolution, bool) or not isinstance(self.resolution, int) or self.resolution < 8:
            raise ValueError(f"resolution must be an integer >= 8 pixels, got {self.resolution!r}")

    @property
    def fovy_deg(self) -> float:
        """Vertical (and, for the square image, horizontal) field of view, degrees."""
        return math.degrees(2.0 * math.atan(self.footprint_half_side / self.altitude))

    @property
    def ground_sample_distance(self) -> float:
        """Ground width of one pixel at nadir, metres."""
        return 2.0 * self.footprint_half_side / self.resolution


@dataclass(frozen=True)
class SceneConfig:
    """The world around the landmarks.

    Attributes:
        camera: The downward camera and flight altitude.
        shadows: Cast shadows (off by default: Mesa's software rasterizer pays
            about 10× for the shadow map).
        ground_half_size: Half-side of the rendered ground plane, metres (it
            must cover everywhere the quadrotor can fly plus the footprint).
        sensor_floor_half_size: Half-side of the sensor floor, metres (0: none):
            a copy of the central part of the ground, made of the very same grid
            quads, that the depth and segmentation pass draws instead of the
            whole ground while the camera sees only ground inside it (MuJoCo
            draws every quad of a plane each frame, and the whole ground is
            about 40 000 of them: most of the render's cost on a software
            rasterizer). The images are the same to the bit; it should cover
            where the quadrotor flies (the landmark area plus the footprint).
            Not built where it would not be smaller than the ground.
        timestep: Physics timestep, seconds.
        substeps: Physics steps per environment step; the quadrotor's mocap
            target is interpolated over them so videos are smooth.
        chase_width: Chase camera image width, pixels.
        chase_height: Chase camera image height, pixels.
        chase_offset: Chase camera position relative to the quadrotor, metres.
        chase_fovy: Chase camera vertical field of view, degrees.
        znear: Near clipping distance, metres.
        zfar: Far clipping distance, metres.
        light_height: Height of the sun light, metres.

    """

    camera: CameraConfig = field(default_factory=CameraConfig)
    shadows: bool = False
    ground_half_size: float = 80.0
    sensor_floor_half_size: float = 24.0
    timestep: float = 0.01
    substeps: int = 10
    chase_width: int = 480
    chase_height: int = 480
    chase_offset: tuple[float, float, float] = (0.0, -8.0, 10.0)
    chase_fovy: float = 60.0
    znear: float = 0.05
    zfar: float = 200.0
    light_height: float = 30.0

    def __post_init__(self) -> None:
        for name in ("ground_half_size", "timestep", "chase_fovy", "znear", "zfar", "light_height"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"SceneConfig.{name} must be a positive number, got {value!r}")
        floor = self.sensor_floor_half_size
        if isinstance(floor, bool) or not isinstance(floor, int | float) or not (math.isfinite(floor) and floor >= 0):
            raise ValueError(f"SceneConfig.sensor_floor_half_size must be a finite number >= 0 metres, got {floor!r}")
        if self.znear >= self.zfar or self.znear >= self.camera.altitude:
            raise ValueError(f"need znear < altitude and znear < zfar, got znear={self.znear}, zfar={self.zfar}")
        for name in ("substeps", "chase_width", "chase_height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"SceneConfig.{name} must be a positive integer, got {value!r}")


CALIBRATED_MEASUREMENT = MeasurementModel(floor=2.65e-5, noise_coef=0.321, pixel_coef=0.0)
"""Per-axis variance of a detection's centre, m², from
``python -m policies.experiments.variance_calibration --poses 150``.

Fitted on 5490 detections of the six library objects at the default camera
(6 m, 100 px, square footprint of half-side 2 m) with depth noise 0-0.1 m:
RMSE per axis 5.1 mm without noise and 6.7 mm at 0.1 m. Refit after changing
the camera or the library.
"""
