"""``LandmarkLocalizationMuJoCo-v0``: the landmark task seen through a rendered camera.

A subclass of ``LandmarkLocalization2D-v0`` that replaces only the sensor. Each
step has two explicit stages: *fly* (:meth:`LandmarkLocalizationMuJoCoEnv.fly`
moves the quadrotor, a mocap body, to the position the 2-D kinematics give,
interpolated over physics substeps), then *sense* (the parent's ``_sense`` hook
asks a :class:`~sim.mujoco.sensor.RenderedSensor` to render depth and
segmentation from the downward camera, detect the landmarks and back-project
their pixels to planar centres; it never moves the quadrotor). Filter,
information update, reward and observation are the parent's code, so a policy
trained in 2-D runs unchanged and any gap in the transfer table is the
perception's doing. The soft FoV is the camera footprint: a square of half-side
2 m on the ground. The sensing model is described in ``docs/METHOD.md`` §7.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import mujoco
import numpy as np

from perception.camera import CameraPose
from perception.detection import BACKGROUND
from sim.config import TaskConfig
from sim.dynamics import move
from sim.landmark_env import LandmarkLocalization2DEnv, check_action, make_task
from sim.mujoco import assets as A
from sim.mujoco.config import MuJoCoSensorConfig, SceneConfig
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import TRAIL_RGBA, build_scene, check_layout, compile_spec, library_objects
from sim.mujoco.sensor import RenderedSensor, SensorReading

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
            horizon: Episode length in steps (default: the task preset of ``n_landmarks``).
            bound: Landmark area half-width, metres (default: the task preset);
                at most the ground's half-size.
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
            ValueError: For a task whose FoV is not the camera footprint, a
                landmark area larger than the ground, unknown objects, or bad settings.

        """
        self.scene_config = scene or SceneConfig()
        self.sensor_config = sensor or MuJoCoSensorConfig()
        cam = self.scene_config.camera
        half = cam.footprint_half_side
        if task is None:
            task = make_task(
                n_landmarks=n_landmarks,
                horizon=horizon,
                bound=bound,
                fov_shape="square",
                fov_size=half,
                sigma=sigma,
                kappa=kappa,
                motion_noise=motion_noise,
                init_info=init_info,
            )
        elif task.sensor.fov_shape != "square" or not np.isclose(task.sensor.fov_size, half):
            raise ValueError(
                f"the MuJoCo camera sees a square of half-side {half} m; the task's FoV is "
                f"{task.sensor.fov_shape} of size {task.sensor.fov_size}"
            )
        ground = self.scene_config.ground_half_size
        if task.bound > ground:
            raise ValueError(
                f"landmark area half-width {task.bound} m exceeds the ground plane: MuJoCo landmarks must lie "
                f"in [-{ground}, {ground}]² (SceneConfig.ground_half_size)"
            )
        self._objects = library_objects(objects)
        super().__init__(task=task, render_mode=render_mode)
        n = task.n_landmarks
        spec = build_scene(self._objects, np.zeros((n, 2)), self.scene_config)
        self.model = compile_spec(spec)
        self.data = mujoco.MjData(self.model)
        self._quad_mocap = self._mocap_id(A.QUADROTOR_BODY)
        self._landmark_mocap = np.array([self._mocap_id(A.landmark_body(j)) for j in range(n)])
        self._chase_cam = camera_id(self.model, A.CHASE_CAMERA)
        self._chase_option = groups_option(A.CHASE_CAMERA_GROUPS)
        self.renderer = OffscreenRenderer(
            self.model,
            max(cam.resolution, self.scene_config.chase_width),
            max(cam.resolution, self.scene_config.chase_height),
        )
        self.sensor = RenderedSensor(self.renderer, cam, self.sensor_config, n)
        """The downward camera's sensor (shares :attr:`renderer` with the chase view)."""
        self.intrinsics = self.sensor.intrinsics
        self._down_cam = self.sensor.camera_id
        self.capture_substeps = capture_substeps
        self._substep_frames: list[np.ndarray] = []
        self._depth_eps: np.ndarray | None = None
        self._last_reading: SensorReading | None = None

    def _mocap_id(self, body: str) -> int:
        return int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)])

    # -- episode state --------------------------------------------------------------------
    def _on_reset(self) -> None:
        n, cam = self.task.n_landmarks, self.scene_config.camera
        ground = self.scene_config.ground_half_size
        try:
            check_layout(self._episode.landmarks, ground_half_size=ground)
        except ValueError as exc:
            self._episode = None
            raise ValueError(f"{exc}: MuJoCo landmarks must lie in [-{ground}, {ground}]² (the ground plane)") from None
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
        self._last_reading = None

    # -- one step: fly, then sense ---------------------------------------------------------
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        target = None
        if self._episode is not None and self.t < self.task.horizon:  # else the parent raises
            target = self._next_position(action)
            self.fly(target)
        obs, reward, terminated, truncated, info = super().step(action)  # senses through _sense
        if target is not None and not np.allclose(self.agent, target):
            raise RuntimeError(f"the quadrotor flew to {target.tolist()} but the task moved to {self.agent.tolist()}")
        reading = self._last_reading
        det = reading.detection
        info.update(
            pixel_counts=det.pixels.copy(),
            truncated=det.truncated.copy(),
            occluded=det.occluded.copy(),
            meas_var=None if reading.variance is None else reading.variance.copy(),
        )
        return obs, reward, terminated, truncated, info

    def _next_position(self, action: Any) -> np.ndarray:
        """Where the 2-D kinematics take the agent this step (the parent's ``move``, same noise)."""
        noise = self._episode.motion_noise[self.t]
        return move(self.agent, check_action(action), self.task.action_scale, noise)

    def _sense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Measure from where the quadrotor is (it has flown already; this never moves it)."""
        eps = None if self._depth_eps is None else self._depth_eps[min(self.t, self.task.horizon - 1)]
        reading = self.sensor.measure(self.data, eps)
        self._last_reading = reading
        det = reading.detection
        return det.detected, det.centres, None if reading.variance is None else reading.variance[:, None]

    def fly(self, target: np.ndarray) -> None:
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
        eps = None if self._depth_eps is None else self._depth_eps[min(self.t, self.task.horizon - 1)]
        return self.sensor.images(self.data, eps)

    def downward_rgb(self) -> np.ndarray:
        """Render the downward camera's RGB image now, (H, W, 3) uint8."""
        return self.sensor.rgb(self.data)

    @property
    def last_sensor_images(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(depth, labels)`` the last step measured from (None after a reset, before the first step)."""
        reading = self._last_reading
        return None if reading is None else (reading.depth, reading.labels)

    def camera_pose(self) -> CameraPose:
        """Current pose of the downward camera."""
        return self.sensor.pose(self.data)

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
        if sensor_images or self._last_reading is None:
            depth, labels = self.sensor_images()
        else:
            depth, labels = self._last_reading.depth, self._last_reading.labels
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
