"""``LandmarkLocalizationMuJoCo-v0``: the landmark task seen through a rendered camera.

A subclass of ``LandmarkLocalization2D-v0`` that replaces only the sensor: each
step moves the quadrotor (a mocap body, interpolated over physics substeps),
renders depth and segmentation from its downward camera, detects the landmarks
and back-projects their pixels to planar centres. Filter, information update,
reward and observation are the parent's code, so a policy trained in 2-D runs
unchanged and any gap in the transfer table is the perception's doing. The soft
FoV is the camera footprint: a square of half-side 2 m on the ground.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import mujoco
import numpy as np

from perception.camera import CameraPose, intrinsics_from_fovy
from perception.detection import BACKGROUND, Detection, detect_landmarks
from perception.noise import add_depth_noise
from sim.config import TaskConfig
from sim.landmark_env import LandmarkLocalization2DEnv, make_task
from sim.mujoco import assets as A
from sim.mujoco.config import MuJoCoSensorConfig, SceneConfig
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import TRAIL_RGBA, build_scene, compile_spec, library_objects

PANEL_PX = 160
"""Side of each sensor panel (RGB, depth, segmentation) in the composite frame, pixels."""
SEG_ALPHA = 0.6
"""Opacity of the segmentation colours over the downward RGB image."""
TRAIL_WIDTH = 0.06
"""Radius of the trajectory capsules drawn in the chase view, metres."""
MARKER_RADIUS = 0.15
"""Radius of the estimate markers drawn in the chase view, metres."""
MARKER_HEIGHT = 1.0
"""Height of the estimate markers, metres (above the tallest library object, so never hidden inside it)."""
ESTIMATE_RGBA = (0.1, 0.9, 0.2, 1.0)
FOOTPRINT_RGBA = (1.0, 0.6, 0.1, 1.0)
FOOTPRINT_WIDTH = 0.03
"""Radius of the footprint outline capsules, metres."""
GROUND_LIFT = 0.02
"""Height of ground decorations above the plane (avoids z-fighting), metres."""
DEPTH_RANGE = 1.5
"""Depth panel colour range below the camera's ground distance, metres."""
SEG_COLOURS = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180], [70, 240, 240]],
    dtype=np.uint8,
)
"""Segmentation overlay colour per landmark id (cycled)."""


class LandmarkLocalizationMuJoCoEnv(LandmarkLocalization2DEnv):
    """Localize landmark objects with a quadrotor's downward depth + segmentation camera.

    Same spaces, reward and ``info`` as the 2-D environment with a square FoV of
    the camera footprint; ``info`` of ``step`` adds ``pixel_counts``,
    ``truncated``, ``occluded`` and ``meas_var`` per landmark. Landmark j shows
    library object ``objects[j % len(objects)]`` with a random heading.
    ``render_mode="rgb_array"`` gives a composite frame: chase view with the
    trajectory, estimates and footprint, and the downward RGB, depth and
    segmentation images.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        n_landmarks: int = 5,
        horizon: int | None = None,
        bound: float | None = None,
        sigma: float = 0.5,
        kappa: float = 0.5,
        motion_noise: float = 0.0,
        init_info: float | list[float] | tuple[float, ...] = 0.5,
        render_mode: str | None = None,
        task: TaskConfig | None = None,
        scene: SceneConfig | None = None,
        sensor: MuJoCoSensorConfig | None = None,
        objects: Sequence[str] = A.LANDMARK_LIBRARY,
        capture_substeps: bool = False,
    ) -> None:
        """Create the environment (builds the scene and an off-screen renderer).

        Args:
            n_landmarks: Number of landmarks.
            horizon: Episode length in steps (default: SPEC preset).
            bound: Landmark area half-width, metres (default: SPEC preset).
            sigma: σ of the information update M = I / σ², metres.
            kappa: Soft-FoV smoothing, metres.
            motion_noise: Motion noise std per axis per step, metres.
            init_info: Initial information, scalar or one value per landmark.
            render_mode: ``None`` or ``"rgb_array"``.
            task: A full task; its FoV must be the camera footprint (square).
            scene: Scene and camera settings.
            sensor: Depth noise, detection and measurement-variance settings.
            objects: Library object names, assigned to landmarks in turn.
            capture_substeps: Keep a composite frame per physics substep for
                smooth videos (see :meth:`pop_substep_frames`).

        Raises:
            ValueError: For a task whose FoV is not the camera footprint, or bad settings.

        """
        self.scene_config = scene or SceneConfig()
        self.sensor_config = sensor or MuJoCoSensorConfig()
        cam = self.scene_config.camera
        half = cam.footprint_half_side
        if task is None:
            task = make_task(n_landmarks, horizon, bound, "square", half, sigma, kappa, motion_noise, init_info)
        elif task.sensor.fov_shape != "square" or not np.isclose(task.sensor.fov_size, half):
            raise ValueError(
                f"the MuJoCo camera sees a square of half-side {half} m; the task's FoV is "
                f"{task.sensor.fov_shape} of size {task.sensor.fov_size}"
            )
        super().__init__(task=task, render_mode=render_mode)
        n = task.n_landmarks
        self._objects = library_objects(objects)
        spec = build_scene(self._objects, np.zeros((n, 2)), self.scene_config)
        self.model = compile_spec(spec)
        self.data = mujoco.MjData(self.model)
        self._quad_mocap = self._mocap_id(A.QUADROTOR_BODY)
        self._landmark_mocap = np.array([self._mocap_id(A.landmark_body(j)) for j in range(n)])
        self._geom_labels = np.full(self.model.ngeom, BACKGROUND, dtype=np.int32)
        for j in range(n):
            self._geom_labels[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, A.landmark_geom(j))] = j
        self._down_cam = camera_id(self.model, A.DOWN_CAMERA)
        self._chase_cam = camera_id(self.model, A.CHASE_CAMERA)
        self._down_option = groups_option(A.DOWN_CAMERA_GROUPS)
        self._chase_option = groups_option(A.CHASE_CAMERA_GROUPS)
        self.intrinsics = intrinsics_from_fovy(cam.fovy_deg, cam.resolution, cam.resolution)
        self.renderer = OffscreenRenderer(
            self.model,
            max(cam.resolution, self.scene_config.chase_width),
            max(cam.resolution, self.scene_config.chase_height),
        )
        self.capture_substeps = capture_substeps
        self._substep_frames: list[np.ndarray] = []
        self._depth_eps: np.ndarray | None = None
        self._last_images: tuple[np.ndarray, np.ndarray] | None = None
        self._last_detection: Detection | None = None
        self._last_var: np.ndarray | None = None

    def _mocap_id(self, body: str) -> int:
        return int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)])

    # -- the sensor ---------------------------------------------------------------------
    def _on_reset(self) -> None:
        n, cam = self.task.n_landmarks, self.scene_config.camera
        # Drawn after the parent's episode, so the 2-D part of the episode is the same as in 2-D.
        yaws = self.np_random.uniform(0.0, 2.0 * np.pi, n)
        noise = self.sensor_config.depth_noise
        shape = (self.task.horizon, cam.resolution, cam.resolution)
        self._depth_eps = self.np_random.standard_normal(shape, dtype=np.float32) if noise.enabled else None
        mujoco.mj_resetData(self.model, self.data)
        for j, (xy, yaw) in enumerate(zip(self._episode.landmarks, yaws, strict=True)):
            self.data.mocap_pos[self._landmark_mocap[j]] = [xy[0], xy[1], 0.0]
            self.data.mocap_quat[self._landmark_mocap[j]] = [np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)]
        self.data.mocap_pos[self._quad_mocap] = [self.agent[0], self.agent[1], cam.altitude]
        mujoco.mj_forward(self.model, self.data)
        self._substep_frames = []
        self._last_images = None
        self._last_detection = None
        self._last_var = None

    def _fly_to(self, target: np.ndarray) -> None:
        """Move the quadrotor to ``target`` (x, y) over the physics substeps."""
        start = self.data.mocap_pos[self._quad_mocap].copy()
        goal = np.array([target[0], target[1], self.scene_config.camera.altitude])
        steps = self.scene_config.substeps
        for k in range(1, steps + 1):
            self.data.mocap_pos[self._quad_mocap] = start + (goal - start) * (k / steps)
            mujoco.mj_step(self.model, self.data)
            if self.capture_substeps and self.render_mode == "rgb_array" and k < steps:
                mujoco.mj_forward(self.model, self.data)
                self._substep_frames.append(self._composite(sensor_images=False))
        mujoco.mj_forward(self.model, self.data)

    def sensor_images(self) -> tuple[np.ndarray, np.ndarray]:
        """Render the downward camera now: ``(depth (H, W) metres with noise, labels (H, W))``."""
        cam = self.scene_config.camera
        depth, labels = self.renderer.depth_and_segmentation(
            self.data, self._down_cam, cam.resolution, cam.resolution, self._down_option, self._geom_labels
        )
        noise = self.sensor_config.depth_noise
        if self._depth_eps is not None:
            depth = add_depth_noise(depth, self._depth_eps[min(self.t, self.task.horizon - 1)], noise)
        return depth, labels

    def downward_rgb(self) -> np.ndarray:
        """Render the downward camera's RGB image now, (H, W, 3) uint8."""
        res = self.scene_config.camera.resolution
        return self.renderer.rgb(self.data, self._down_cam, res, res, self._down_option)

    @property
    def last_sensor_images(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(depth, labels)`` the last step measured from (None before the first step)."""
        return self._last_images

    def camera_pose(self) -> CameraPose:
        """Current pose of the downward camera."""
        return CameraPose.from_opengl(self.data.cam_xpos[self._down_cam], self.data.cam_xmat[self._down_cam])

    def _sense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        self._fly_to(self.agent)
        depth, labels = self.sensor_images()
        self._last_images = (depth, labels)
        sensor = self.sensor_config
        det = detect_landmarks(
            depth, labels, self.intrinsics, self.camera_pose(), self.task.n_landmarks, sensor.detection
        )
        self._last_detection = det
        if sensor.measurement is None:
            self._last_var = None
            return det.detected, det.centres, None
        noise_std = float(sensor.depth_noise.std_at(self.scene_config.camera.altitude))
        var = sensor.measurement.variance(det.pixels, noise_std)
        self._last_var = var
        return det.detected, det.centres, var[:, None]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        det = self._last_detection
        info.update(
            pixel_counts=det.pixels.copy(),
            truncated=det.truncated.copy(),
            occluded=det.occluded.copy(),
            meas_var=None if self._last_var is None else self._last_var.copy(),
        )
        return obs, reward, terminated, truncated, info

    # -- rendering -------------------------------------------------------------------------
    def pop_substep_frames(self) -> list[np.ndarray]:
        """Composite frames captured between steps (``capture_substeps=True``), oldest first."""
        frames, self._substep_frames = self._substep_frames, []
        return frames

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._episode is None:
            return None
        return self._composite(sensor_images=True)

    def _decorate(self, scene: mujoco.MjvScene) -> None:
        """Trajectory, estimates and the camera footprint, drawn into the chase view."""
        alt = self.scene_config.camera.altitude
        eye = np.eye(3).ravel()

        def add(kind: int, size: float, rgba: tuple, a: np.ndarray, b: np.ndarray | None = None) -> None:
            if scene.ngeom >= scene.maxgeom:
                return
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, kind, np.full(3, size), a, eye, np.asarray(rgba, dtype=np.float32))
            if b is not None:
                mujoco.mjv_connector(geom, kind, size, a, b)
            scene.ngeom += 1

        traj = self._trajectory + [self.data.mocap_pos[self._quad_mocap][:2].copy()]
        for p, q in zip(traj[:-1], traj[1:], strict=True):
            if np.linalg.norm(q - p) > 1e-6:
                add(mujoco.mjtGeom.mjGEOM_CAPSULE, TRAIL_WIDTH, TRAIL_RGBA, np.r_[p, alt], np.r_[q, alt])
        for mu in self.mean:
            add(mujoco.mjtGeom.mjGEOM_SPHERE, MARKER_RADIUS, ESTIMATE_RGBA, np.r_[mu, MARKER_HEIGHT])
        here = self.data.mocap_pos[self._quad_mocap][:2]
        h = self.scene_config.camera.footprint_half_side
        corners = [here + np.array(c) * h for c in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            add(
                mujoco.mjtGeom.mjGEOM_CAPSULE,
                FOOTPRINT_WIDTH,
                FOOTPRINT_RGBA,
                np.r_[a, GROUND_LIFT],
                np.r_[b, GROUND_LIFT],
            )

    def _composite(self, sensor_images: bool) -> np.ndarray:
        cfg = self.scene_config
        chase = self.renderer.rgb(
            self.data, self._chase_cam, cfg.chase_width, cfg.chase_height, self._chase_option, self._decorate
        )
        rgb = self.downward_rgb()
        if sensor_images or self._last_images is None:
            depth, labels = self.sensor_images()
            if self._last_images is None:
                self._last_images = (depth, labels)
        else:
            depth, labels = self._last_images
        ground = float(self.data.cam_xpos[self._down_cam][2])
        scaled = np.clip((ground - depth) / DEPTH_RANGE, 0.0, 1.0)
        depth_img = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)[..., ::-1]
        overlay = rgb.copy()
        fg = labels != BACKGROUND
        colours = SEG_COLOURS[labels[fg] % len(SEG_COLOURS)]
        overlay[fg] = (SEG_ALPHA * colours + (1 - SEG_ALPHA) * rgb[fg]).astype(np.uint8)
        panels = [_panel(rgb, "downward RGB"), _panel(depth_img, "depth"), _panel(overlay, "segmentation")]
        side = np.concatenate(panels, axis=0)
        chase = cv2.resize(chase, (chase.shape[1] * side.shape[0] // chase.shape[0], side.shape[0]))
        _label(chase, f"step {self.t}/{self.task.horizon}")
        return np.ascontiguousarray(np.concatenate([chase, side], axis=1))

    def close(self) -> None:
        renderer = getattr(self, "renderer", None)
        if renderer is not None:
            renderer.close()
        super().close()


def _panel(image: np.ndarray, title: str) -> np.ndarray:
    panel = cv2.resize(np.ascontiguousarray(image), (PANEL_PX, PANEL_PX), interpolation=cv2.INTER_NEAREST)
    _label(panel, title)
    return panel


def _label(image: np.ndarray, text: str) -> None:
    cv2.putText(image, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
