"""The MuJoCo environment's sensor: the downward camera's images turned into measurements.

:class:`RenderedSensor` holds what a measurement needs (the renderer, the camera,
the geom labels, the depth noise, the detection and the measurement-variance
settings) and nothing about the episode: :meth:`RenderedSensor.measure` renders
the current ``MjData``, adds the given depth noise, detects the landmarks and
returns a :class:`SensorReading`. The environment flies the quadrotor first and
then asks the sensor, so other sensors (other cameras, learned detectors) can be
composed in its place. The sensing model is described in ``docs/METHOD.md`` §7.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from perception.camera import CameraPose, intrinsics_from_fovy
from perception.detection import BACKGROUND, Detection, detect_landmarks
from perception.noise import add_depth_noise
from sim.mujoco import assets as A
from sim.mujoco.config import CameraConfig, MuJoCoSensorConfig
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option


@dataclass(frozen=True)
class SensorReading:
    """One measurement of the downward camera.

    Attributes:
        detection: Per-landmark detection (centres, pixel counts, flags).
        depth: The depth image measured from, metres (noise included), (H, W).
        labels: Landmark id per pixel, −1 for the background, (H, W).
        variance: Per-axis variance of each centre, m², (n,); None when the
            sensor uses the 2-D sensor's σ² instead.

    """

    detection: Detection
    depth: np.ndarray
    labels: np.ndarray
    variance: np.ndarray | None


class RenderedSensor:
    """Depth + segmentation from the quadrotor's downward camera, detected and back-projected.

    The renderer is shared (the environment renders its chase view with it) and
    belongs to the caller, who closes it.
    """

    def __init__(
        self,
        renderer: OffscreenRenderer,
        camera: CameraConfig,
        settings: MuJoCoSensorConfig,
        n_landmarks: int,
    ) -> None:
        """Look up the camera and the landmark geoms in the renderer's model.

        Args:
            renderer: Renderer of the scene's model.
            camera: The downward camera's settings (resolution, altitude, FoV).
            settings: Depth noise, detection and measurement-variance settings.
            n_landmarks: Landmarks in the scene (geoms ``landmark_<j>_visual``).

        Raises:
            ValueError: If the model lacks the downward camera or a landmark geom.

        """
        self.renderer = renderer
        self.camera = camera
        self.settings = settings
        self.n_landmarks = n_landmarks
        model = renderer.model
        self.camera_id = camera_id(model, A.DOWN_CAMERA)
        self.option = groups_option(A.DOWN_CAMERA_GROUPS)
        self.geom_labels = np.full(model.ngeom, BACKGROUND, dtype=np.int32)
        for j in range(n_landmarks):
            gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, A.landmark_geom(j))
            if gid < 0:
                raise ValueError(f"model has no landmark geom {A.landmark_geom(j)!r}")
            self.geom_labels[gid] = j
        res = camera.resolution
        self.intrinsics = intrinsics_from_fovy(camera.fovy_deg, res, res)

    def images(self, data: mujoco.MjData, depth_eps: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Render now: ``(depth (H, W) metres, labels (H, W))``.

        Args:
            data: Simulation state (after ``mj_forward``).
            depth_eps: Standard normal draws (H, W) scaled by the depth noise
                model; None renders noise-free depth.

        """
        res = self.camera.resolution
        depth, labels = self.renderer.depth_and_segmentation(
            data, self.camera_id, res, res, self.option, self.geom_labels
        )
        if depth_eps is not None:
            depth = add_depth_noise(depth, depth_eps, self.settings.depth_noise)
        return depth, labels

    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        """The downward camera's RGB image now, (H, W, 3) uint8."""
        res = self.camera.resolution
        return self.renderer.rgb(data, self.camera_id, res, res, self.option)

    def pose(self, data: mujoco.MjData) -> CameraPose:
        """The downward camera's pose in ``data``."""
        return CameraPose.from_opengl(data.cam_xpos[self.camera_id], data.cam_xmat[self.camera_id])

    def measure(self, data: mujoco.MjData, depth_eps: np.ndarray | None = None) -> SensorReading:
        """Render, add depth noise, detect and back-project every landmark.

        Args:
            data: Simulation state with the quadrotor where it measures from.
            depth_eps: Standard normal draws (H, W) for the depth noise (None: none).

        """
        depth, labels = self.images(data, depth_eps)
        det = detect_landmarks(
            depth, labels, self.intrinsics, self.pose(data), self.n_landmarks, self.settings.detection
        )
        model = self.settings.measurement
        variance = None
        if model is not None:
            noise_std = float(self.settings.depth_noise.std_at(self.camera.altitude))
            variance = model.variance(det.pixels, noise_std)
        return SensorReading(det, depth, labels, variance)
