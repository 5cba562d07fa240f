"""``LandmarkLocalizationMuJoCo-v0``: the landmark task seen through a rendered camera.

A subclass of ``LandmarkLocalization2D-v0`` that replaces only the sensor. Each
step has two explicit stages: *fly* (:meth:`LandmarkLocalizationMuJoCoEnv.fly`
moves the quadrotor, a mocap body, to the position the 2-D kinematics give,
over physics substeps: straight for ``fidelity="ideal"``, else with the
multicopter flight model of :mod:`sim.mujoco.flight`), then *sense* (the
parent's ``_sense`` hook asks the sensor, the
:class:`~sim.mujoco.sensor.SensorChain` of the preset (every preset, ``ideal``
included, runs this one chain), to render the downward camera, detect the
landmarks and back-project their pixels to planar centres at the drone's
estimated pose; it never moves the quadrotor). Beside
the policy's state, :attr:`consistency` keeps an evaluation posterior whose
NEES tests the calibrated V (docs/METHOD.md §7). Filter,
information update, reward and observation are the parent's code, so a policy
trained in 2-D runs unchanged and any gap in the transfer table is the
perception's doing. The soft FoV is the camera footprint: a square of half-side
2 m on the ground. The sensing model is described in ``docs/METHOD.md`` §7.

Why one module: the env's options (world, fidelity, terrain, distractors), its episode
state (scene, flight, pose error, tracking, evaluation posterior) and the two hooks it
fills in the parent's step read and write the same fields; the stages themselves live in
:mod:`sim.mujoco.sensor`, :mod:`sim.mujoco.flight` and :mod:`perception`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import cv2
import mujoco
import numpy as np

from perception.association import LandmarkPrediction
from perception.camera import CameraPose
from perception.detection import BACKGROUND
from perception.pose import PoseError, ground_shift, pose_error_init, pose_error_step, small_rotation_of
from sim.config import TaskConfig
from sim.fov import in_fov
from sim.landmark_env import LandmarkLocalization2DEnv, make_task
from sim.mujoco import assets
from sim.mujoco.catalog import CatalogEntry, apply_calibration, resolve_objects
from sim.mujoco.config import SceneConfig
from sim.mujoco.consistency import ConsistencyFilter, bias_components
from sim.mujoco.distractors import DistractorConfig, DistractorSet, as_distractor_config
from sim.mujoco.fidelity import FidelityConfig, own_pose, resolve_fidelity
from sim.mujoco.flight import (
    _GL_TO_CV,
    NADIR_CAMERA,
    end_acceleration,
    gauss_markov_end,
    gauss_markov_noise,
    gauss_markov_run,
    sample_segment,
    segment_duration,
    small_rotations,
    thrust_attitude,
    thrust_attitude_one,
    yaw_rotation,
)
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import TRAIL_RGBA, build_scene, check_ground, check_layout, compile_spec
from sim.mujoco.sensor import LandmarkTracking, SensorChain, SensorReading, geom_colours
from sim.mujoco.terrain import TerrainConfig, as_terrain, surface_height
from sim.sensor_model import Reading, SensorModel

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


class FlightPath(NamedTuple):
    """One flight sampled at the physics substeps (:func:`flight_path`)."""

    positions: np.ndarray
    """(k, 3) positions, m."""
    bodies: np.ndarray
    """(k, 3, 3) body rotations."""
    cameras: np.ndarray
    """(k, 3, 3) camera rotations, OpenCV axes."""
    duration: float
    """Duration of the flight, s."""
    times: np.ndarray
    """(k,) sample times, s."""
    acceleration: np.ndarray
    """(k, 3) accelerations, m/s²."""


_NO_ACCELERATION = (0.0, 0.0, 0.0)
"""The end of a flight's acceleration as :func:`thrust_attitude_one` reads it (see :meth:`Flight.end`)."""


class DrawnProcess(NamedTuple):
    """A Gauss–Markov process over one flight's substeps, its draws made (:func:`~sim.mujoco.flight.gauss_markov_path`).

    The end value is computed at once (the next flight starts from it); the values
    at every substep only where something shows them (:meth:`path`).
    """

    start: np.ndarray
    """The value before the flight."""
    noise: np.ndarray
    """(k, ...) scaled draws, one per substep."""
    phi: float
    """The factor of one substep, exp(−dt/τ)."""
    end: np.ndarray
    """The value at the last substep: :meth:`path`'s last row to the bit."""

    @classmethod
    def draw(
        cls, start: np.ndarray, k: int, dt: float, tau: float, std: float, rng: np.random.Generator
    ) -> DrawnProcess:
        """Draw it over ``k`` substeps of ``dt`` s: the draws of :func:`~sim.mujoco.flight.gauss_markov_path`."""
        noise, phi = gauss_markov_noise(start, k, dt, tau, std, rng)
        return cls(start, noise, phi, gauss_markov_end(start, noise, phi))

    def path(self) -> np.ndarray:
        """The values (k, ...) at every substep: :func:`~sim.mujoco.flight.gauss_markov_path` of the same draws."""
        return gauss_markov_run(self.start, self.noise, self.phi)


class Flight(NamedTuple):
    """One rest-to-rest flight with its random draws made (:func:`plan_flight`).

    Its end pose costs a few scalar operations (:meth:`end`); the poses at every
    physics substep (:meth:`path`) are computed only where something shows them
    (a video, :attr:`LandmarkLocalizationMuJoCoEnv.flight_log`). The end pose is
    the path's last row to the bit: the same operations in the same order.
    """

    start: np.ndarray
    """(3,) start position, m."""
    goal: np.ndarray
    """(3,) end position, m."""
    duration: float
    """Duration, s."""
    times: np.ndarray
    """(k,) substep times, s (read-only: shared by the flights of one duration)."""
    jitter_process: DrawnProcess
    """The hover disturbance (roll, pitch) over the flight, rad (:attr:`jitter`)."""
    residual_process: DrawnProcess
    """The gimbal pointing residual over the flight, rad (:attr:`residual`)."""
    yaw: float
    """Heading held, rad."""
    commanded: np.ndarray | None
    """The gimbal's commanded camera rotation (None: rigid mount)."""
    config: FidelityConfig
    """The preset flown."""

    @property
    def jitter(self) -> np.ndarray:
        """(k, 2) hover disturbance (roll, pitch) at the substeps, rad."""
        return self.jitter_process.path()

    @property
    def residual(self) -> np.ndarray:
        """(k, 3) gimbal pointing residual at the substeps, rad."""
        return self.residual_process.path()

    def end(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(position (3,), body rotation (3, 3), camera rotation (3, 3))`` at the last substep."""
        fc = self.config.flight
        delta = self.goal - self.start
        dist = _norm(delta)
        along = end_acceleration(float(self.times[-1]), dist, self.duration, fc.profile, fc.max_acceleration)
        if along == 0.0:
            # Every flight ends at rest: ±0 times the direction, which the thrust's + 0.0 and + g turn into (0, 0, g).
            acc = _NO_ACCELERATION
        else:
            acc = along * (delta / dist if dist > 0 else np.zeros_like(delta))
        roll, pitch = self.jitter_process.end.tolist()
        body = small_rotation_of(roll, pitch, 0.0) @ thrust_attitude_one(acc, self.yaw)
        if self.commanded is None:
            return self.goal, body, body @ NADIR_CAMERA
        return self.goal, body, small_rotation_of(*self.residual_process.end.tolist()) @ self.commanded

    def path(self) -> FlightPath:
        """The flight at every substep."""
        substeps = len(self.times)
        pos, _, acc = sample_segment(self.start, self.goal, self.times, self.duration, self.config.flight)
        pos[-1] = self.goal
        bodies = small_rotations(np.c_[self.jitter, np.zeros(substeps)]) @ thrust_attitude(acc, self.yaw)
        if self.commanded is None:
            cameras = bodies @ NADIR_CAMERA
        else:
            cameras = small_rotations(self.residual) @ self.commanded
        return FlightPath(pos, bodies, cameras, self.duration, self.times, acc)


def plan_flight(
    start: np.ndarray, goal: np.ndarray, fidelity: FidelityConfig, flight: FlightState, substeps: int
) -> Flight:
    """One rest-to-rest flight of the preset's multicopter model over ``substeps`` physics substeps.

    The path and its acceleration from the velocity profile, the body's attitude
    from the thrust direction turned by the hover disturbance, the camera on its
    gimbal (commanded nadir turned by the residual) or rigid; ``flight``'s
    disturbance and residual states advance (its ``commanded`` is set). Both
    MuJoCo environments fly through it.

    Raises:
        ValueError: For non-finite waypoints.

    """
    cfg = fidelity
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    if not all(map(math.isfinite, start.tolist() + goal.tolist())):
        raise ValueError("waypoints must be finite")
    duration = segment_duration(_norm(goal - start), cfg.flight)
    times = _substep_times(duration, substeps)
    # math.radians multiplies by the same double π/180 as np.radians.
    yaw = math.radians(cfg.flight.yaw_deg)
    dt = duration / substeps
    jitter = DrawnProcess.draw(flight.jitter, substeps, dt, cfg.flight.attitude_jitter_tau,
                               math.radians(cfg.flight.attitude_jitter_std), flight.rng)  # fmt: skip
    residual = DrawnProcess.draw(flight.residual, substeps, dt, cfg.mount.residual_tau,
                                 math.radians(cfg.mount.residual_std), flight.rng)  # fmt: skip
    flight.jitter, flight.residual = jitter.end, residual.end
    flight.commanded = _commanded(yaw) if cfg.mount.mount == "gimbal" else None
    return Flight(start, goal, duration, times, jitter, residual, yaw, flight.commanded, cfg)


def _place(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """The stages of ``mj_forward`` that place a scene without degrees of freedom: poses, then cameras and lights.

    With no joints, actuators, tendons, sensors or flexes, and no contacts (every
    body is the world's or a mocap body, whose geoms MuJoCo never collides), the other
    stages change nothing the sensor or the renderer reads; these three compute
    every body, geom, camera and light pose as ``mj_forward`` does (``mj_comPos``
    for cameras and lights that track a subtree's centre of mass).
    """
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)


def _norm(vector: np.ndarray) -> float:
    """``float(np.linalg.norm(vector))`` of a float vector: the same dot product and square root, no wrapper."""
    return math.sqrt(vector.dot(vector))


@functools.lru_cache(maxsize=8)
def _substep_numbers(substeps: int) -> np.ndarray:
    """1, 2, ..., substeps (read-only: shared by every flight)."""
    numbers = np.arange(1, substeps + 1)
    numbers.setflags(write=False)
    return numbers


@functools.lru_cache(maxsize=64)
def _substep_times(duration: float, substeps: int) -> np.ndarray:
    """``duration * (1, 2, ..., substeps) / substeps``, s (read-only: most flights fly the nominal duration)."""
    times = duration * _substep_numbers(substeps) / substeps
    times.setflags(write=False)
    return times


@functools.lru_cache(maxsize=8)
def _commanded(yaw: float) -> np.ndarray:
    """The gimbal's commanded camera rotation at heading ``yaw`` (read-only: shared by every flight)."""
    rotation = yaw_rotation(yaw) @ NADIR_CAMERA
    rotation.setflags(write=False)
    return rotation


def flight_path(
    start: np.ndarray, goal: np.ndarray, fidelity: FidelityConfig, flight: FlightState, substeps: int
) -> FlightPath:
    """:func:`plan_flight` sampled at every substep (:meth:`Flight.path`)."""
    return plan_flight(start, goal, fidelity, flight, substeps).path()


class LandmarkLocalizationMuJoCoEnv(LandmarkLocalization2DEnv):
    """Localize landmark objects with a quadrotor's downward depth + segmentation camera.

    The 2-D task (:class:`~sim.landmark_env.LandmarkLocalization2DEnv`) with its
    sensor replaced: each step the task's kinematics move the agent, the
    quadrotor flies there (:meth:`fly`, through the parent's ``_on_move``), and
    the preset's sensor chain renders and perceives (``_sense``). Landmark j shows
    catalog object ``objects[j % len(objects)]`` with a random heading (or the
    authored ``landmark_yaws``).

    ## Action, observation, reward

    The 2-D environment's, with a square FoV of the camera footprint (half-side
    2 m at the default camera); the observation and the reward use the robot's
    estimated position wherever the preset has a navigation error.

    ## Info (``step``), beside the 2-D environment's

    | key | shape | what |
    | --- | --- | --- |
    | ``pixel_counts`` | (n,) | pixels of each landmark's detection (0: none) |
    | ``truncated`` | (n,) bool | detections cut by the image border (centred from the known footprint) |
    | ``occluded`` | (n,) bool | landmarks hidden in part by another object |
    | ``meas_var`` | (n,) or None | the V each detection was fused with, m² per axis |
    | ``false_association`` | (n,) bool | detections made mostly of another object's or the ground's pixels |
    | ``nees``, ``nees_image`` | (n,) | at the episode's end: the evaluation posteriors' NEES |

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
        objects: Sequence[CatalogEntry] | str = assets.LANDMARK_LIBRARY,
        capture_substeps: bool = False,
        fidelity: str | FidelityConfig | None = None,
        object_footprint: float | None = None,
        distractors: int | DistractorConfig = 0,
        landmark_yaws: Sequence[float] | None = None,
        ground: str = "checker",
        terrain: float | TerrainConfig | None = None,
        calibration: str | None = None,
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
            objects: The object catalog, assigned to landmarks in turn: library
                names, mesh files or folders of them (:mod:`sim.mujoco.catalog`).
            capture_substeps: Keep a composite frame per physics substep for
                smooth videos (see :meth:`pop_substep_frames`).
            fidelity: The sensor chain: a preset name of
                :data:`~sim.mujoco.fidelity.PRESETS` or a
                :class:`~sim.mujoco.fidelity.FidelityConfig` (None: ``"realistic"``).
            object_footprint: Scale the catalog's mesh files to this largest planar
                extent, metres (None: their own sizes, in metres).
            distractors: Objects that are no landmarks (:mod:`sim.mujoco.distractors`):
                a number (drawn from the landmarks' catalog at every reset) or a
                :class:`~sim.mujoco.distractors.DistractorConfig`.
            landmark_yaws: Fixed landmark headings, radians, one per landmark (an
                authored scene's); None: drawn at every reset.
            ground: The ground's texture: ``"checker"`` (default), ``"flat"``,
                ``"noise"`` or an image file (:func:`sim.mujoco.scene.check_ground`).
            terrain: A height-field ground (:mod:`sim.mujoco.terrain`): an amplitude
                in metres (procedural) or a :class:`~sim.mujoco.terrain.TerrainConfig`;
                None: the flat plane. Landmarks and distractors rest on it; the
                altitude is over the take-off point (the origin, at z = 0).
            calibration: A catalog's own calibration file (the shared part of V per
                object, :func:`sim.mujoco.catalog.apply_calibration`); None: the
                preset's (library shapes their own, other objects the default).

        Raises:
            ValueError: For a task whose FoV is not the camera footprint, a
                landmark area larger than the ground, unknown or bad objects, or bad settings.

        """
        self.scene_config = scene or SceneConfig()
        self.ground = check_ground(ground)
        """The ground's texture."""
        self.terrain = as_terrain(terrain)
        """The ground's height field (flat: the plane)."""
        self.fidelity = resolve_fidelity(fidelity)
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
        self._objects = resolve_objects(objects, object_footprint, self.scene_config)
        if calibration is not None:
            self.fidelity, self._objects = apply_calibration(self.fidelity, self._objects, calibration)
        self.distractors = DistractorSet(as_distractor_config(distractors), self._objects, self.scene_config)
        """The scene's objects that are no landmarks."""
        self._landmark_yaws = None if landmark_yaws is None else np.asarray(landmark_yaws, dtype=float)
        super().__init__(task=task, render_mode=render_mode, sensor_model=RenderedModel(self.fidelity, cam.altitude))
        n = task.n_landmarks
        if self._landmark_yaws is not None and self._landmark_yaws.shape != (n,):
            raise ValueError(f"landmark_yaws must hold {n} headings (one per landmark), got {landmark_yaws!r}")
        ds = self.distractors
        spec = build_scene(self._objects, np.zeros((n, 2)), self.scene_config, ground=self.ground,
                           terrain=self.terrain, distractor_objects=ds.objects,
                           distractor_positions=ds.initial_positions())  # fmt: skip
        self.model = compile_spec(spec)
        self._ground_data = mujoco.MjData(self.model)  # the static ground's pose, for placing objects on it
        mujoco.mj_forward(self.model, self._ground_data)
        ds.bind(self.model, n)
        self.data = mujoco.MjData(self.model)
        self._quad_mocap = self._mocap_id(assets.QUADROTOR_BODY)
        self._quad_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, assets.QUADROTOR_BODY)
        self._landmark_mocap = np.array([self._mocap_id(assets.landmark_body(j)) for j in range(n)])
        self._chase_cam = camera_id(self.model, assets.CHASE_CAMERA)
        self._chase_option = groups_option(assets.CHASE_CAMERA_GROUPS)
        self.renderer = OffscreenRenderer(
            self.model,
            max(cam.resolution, self.scene_config.chase_width),
            max(cam.resolution, self.scene_config.chase_height),
        )
        self._calibrations = [self._objects[j % len(self._objects)].calibration for j in range(n)]
        """The library object each landmark's calibration terms are looked up by."""
        self.sensor = SensorChain(self.renderer, cam, self.fidelity, n, self._calibrations)
        """The downward camera's sensor chain (shares :attr:`renderer` with the chase view)."""
        self._colours = self.sensor.colours  # what the RGB detector expects the landmarks to look like
        # The declared distractors, which the RGB detector's association counts as clutter of their colours.
        self._distractor_colours = geom_colours(self.model, [assets.distractor_geom(k) for k in range(ds.count)])
        self._tracking: LandmarkTracking | None = None
        self._size_prediction: LandmarkPrediction | None = None
        self.intrinsics = self.sensor.intrinsics
        self._down_cam = self.sensor.camera_id
        self.capture_substeps = capture_substeps
        self._substep_frames: list[np.ndarray] = []
        self._last_reading: SensorReading | None = None
        self._flight = FlightState.zero()
        self._last_flight: Flight | None = None
        self._flight_log: dict[str, np.ndarray] | None = {}
        self._quat = np.zeros(4)
        m = self.model
        # Nothing but poses to compute after a flight (see _place): no dynamics, actuators, tendons, sensors or flexes.
        self._placement_only = m.nv == 0 and m.nu == 0 and m.ntendon == 0 and m.nsensor == 0 and m.nflex == 0
        self.consistency = ConsistencyFilter(bias_components(self.fidelity, cam.altitude))
        """Evaluation posterior with the V of each detection the policy's filter uses (docs/METHOD.md §7)."""
        self.image_consistency = ConsistencyFilter(bias_components(self.fidelity, cam.altitude, navigation=False))
        """The same posterior fed with the detections less their true navigation shift: tests the image V alone
        (the gimbal's pointing residual, which the drone does not know, stays a bias state)."""

    def ground_height(self, xy: np.ndarray) -> np.ndarray:
        """Height of the ground under positions (k, 2), metres (0 on the flat plane)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if self.terrain.flat:
            return np.zeros(len(xy))
        return surface_height(self.model, self._ground_data, xy)

    def _mocap_id(self, body: str) -> int:
        return int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)])

    # -- episode state --------------------------------------------------------------------
    def _on_reset(self) -> None:
        self.renderer.check_owner()  # an env inherited through a fork fails here, not at its first render
        n, cam = self.task.n_landmarks, self.scene_config.camera
        ground = self.scene_config.ground_half_size
        try:
            check_layout(self._episode.landmarks, ground_half_size=ground)
        except ValueError as exc:
            self._episode = None
            raise ValueError(f"{exc}: MuJoCo landmarks must lie in [-{ground}, {ground}]² (the ground plane)") from None
        # Drawn after the parent's episode, so the 2-D part of the episode is the same as in 2-D.
        yaws = self.np_random.uniform(0.0, 2.0 * np.pi, n)
        yaws = yaws if self._landmark_yaws is None else self._landmark_yaws
        # One child generator for the chain, seeded from the episode's: same seed, same episode.
        rng = np.random.default_rng(self.np_random.integers(2**63))
        # The flight's attitude states; its navigation error is unused here (the task's is self.pose_error,
        # drawn like the twin's), but its draw keeps the chain's stream of the measured results.
        self._flight = FlightState.initial(self.fidelity, rng)
        mujoco.mj_resetData(self.model, self.data)
        # A spawned generator: the chain's stream is the same with and without distractors.
        self.distractor_positions = self.distractors.place(self.data, rng.spawn(1)[0], self._episode.landmarks,
                                                           self.task.bound, self.ground_height)  # fmt: skip
        base = self.ground_height(self._episode.landmarks)
        for j, (xy, yaw) in enumerate(zip(self._episode.landmarks, yaws, strict=True)):
            self.data.mocap_pos[self._landmark_mocap[j]] = [xy[0], xy[1], base[j]]
            self.data.mocap_quat[self._landmark_mocap[j]] = [np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)]
        self.data.mocap_pos[self._quad_mocap] = [self.agent[0], self.agent[1], cam.altitude]
        self.model.cam_quat[self._down_cam] = [1.0, 0.0, 0.0, 0.0]
        mujoco.mj_forward(self.model, self.data)
        self._substep_frames = []
        self._last_reading = None
        self._last_flight, self._flight_log = None, {}
        scale = self.fidelity.variance_scale
        self._shared = scale * np.array([self.fidelity.shared_variance_of(name) for name in self._calibrations])
        self.consistency.reset(self._episode.mean, self.task.sensor.sigma**2, self._shared)
        self.image_consistency.reset(self._episode.mean, self.task.sensor.sigma**2, self._shared)
        self._size_prediction = LandmarkPrediction.independent(self._episode.mean, 1.0)
        # The RGB detector's tracker starts from μ₀ with its own spread (sim.dynamics.sample_episode).
        self._tracking = None
        if self.fidelity.segmentation == "rgb_detector":
            self._tracking = LandmarkTracking(self.fidelity, self._colours, self._episode.mean,
                                              self.task.sensor.sigma**2, cam.altitude, self._distractor_colours,
                                              (2.0 * self.task.bound) ** 2,
                                              self.sensor.silhouettes if self.terrain.flat else None)  # fmt: skip

    # -- one step: fly, then sense ---------------------------------------------------------
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)  # flies in _on_move, senses in _sense
        reading = self._last_reading
        det = reading.detection
        info.update(
            pixel_counts=det.pixels.copy(),
            truncated=det.truncated.copy(),
            occluded=det.occluded.copy(),
            meas_var=None if reading.variance is None else reading.variance.copy(),
            false_association=reading.false_association.copy(),
        )
        if terminated or truncated:
            info["nees"] = self.consistency.nees(self._episode.landmarks)
            info["nees_image"] = self.image_consistency.nees(self._episode.landmarks)
        return obs, reward, terminated, truncated, info

    def _on_move(self) -> None:
        """Fly the quadrotor to where the task's step moved the agent."""
        self.fly(self.agent)

    def _sense(self) -> Reading:
        """Measure from where the quadrotor is (it has flown already; this never moves it)."""
        f = self._flight
        error = PoseError(self.pose_error[:3], self.pose_error[3:])  # the task's navigation error, not f's
        tracking = self._tracking  # only the RGB detector is told the landmarks
        if tracking is not None:
            prediction = tracking.prediction(f.duration)
        else:
            # True labels read the prediction's size alone (perceive), so the prior's, built at reset, serves.
            prediction = self._size_prediction
        reading = self.sensor.measure(self.data, error, f.commanded, prediction, f.rng)
        self._last_reading = reading
        det = reading.detection
        if tracking is not None:
            tracking.fuse(det, reading.image_variance)
        # The evaluation posteriors (not the policy's state): the filter's V, the pose part as bias states.
        self.consistency.predict(self._flight.duration)
        white = np.maximum(reading.image_variance - self._shared, 1e-8)  # the shared part is a state
        estimated = self.estimated_agent
        self.consistency.update(det.detected, det.centres, white, estimated)
        # The image posterior tests the image V: of the detections made of their own landmark's pixels (a wrong
        # association is an error of another kind, counted in false_association; it would lock the posterior
        # onto another object and gate out the landmark's own detections).
        own = det.detected & ~reading.false_association
        if own.any():  # the known shift enters the update of detected landmarks only
            camera = self.data.cam_xpos[self._down_cam]
            offset = self._episode.landmarks - camera[:2]
            rigid = self.fidelity.mount.mount == "rigid"
            known = det.centres - ground_shift(offset, float(camera[2]), self.pose_error, rigid)
            self.image_consistency.update(own, known, white, estimated)
        inside = in_fov(self.agent, self._episode.landmarks, self.task.sensor)
        return Reading(det.detected, det.centres, reading.variance, inside)

    def fly(self, target: np.ndarray) -> None:
        """Move the quadrotor to ``target`` (x, y) over the physics substeps.

        The preset's multicopter model of :mod:`sim.mujoco.flight` (the one the
        exploration env flies too): its velocity profile over the step's duration
        (``ideal``: constant velocity), the body's attitude from the thrust
        direction (tilt atan(a/g)) plus the hover disturbance, the camera on its
        gimbal (with its residual) or rigid. The navigation error advances with
        the task's step (:class:`~sim.landmark_env.LandmarkLocalization2DEnv`), by
        the same flight time.

        The scene is kinematic (a mocap quadrotor, no degrees of freedom), so what
        the camera sees after the flight depends on its end pose alone: the
        substeps are stepped one by one only where a video captures them or the
        model has dynamics; otherwise the end pose is set and the clock advanced
        by the same substeps.
        """
        cfg, f = self.fidelity, self._flight
        start = self.data.mocap_pos[self._quad_mocap].copy()
        goal = np.array([target[0], target[1], self.scene_config.camera.altitude])
        steps = self.scene_config.substeps
        flight = plan_flight(start, goal, cfg, f, steps)
        self._last_flight, self._flight_log = flight, None
        capture = self.capture_substeps and self.render_mode == "rgb_array"
        if capture or self.model.nv > 0:
            self._fly_substeps(flight, capture)
        else:
            _, body, camera = flight.end()
            mujoco.mju_mat2Quat(self._quat, body.ravel())
            self.data.mocap_pos[self._quad_mocap] = goal
            self.data.mocap_quat[self._quad_mocap] = self._quat
            mujoco.mju_mat2Quat(self._quat, (body.T @ camera @ _GL_TO_CV).ravel())
            self.model.cam_quat[self._down_cam] = self._quat
            clock, dt = float(self.data.time), float(self.model.opt.timestep)
            for _ in range(steps):  # mj_step's clock, one timestep per substep
                clock += dt
            self.data.time = clock
            if self._placement_only:
                f.duration = flight.duration
                _place(self.model, self.data)
                return
        f.duration = flight.duration
        mujoco.mj_forward(self.model, self.data)

    def _fly_substeps(self, flight: Flight, capture: bool) -> None:
        """Step the physics through every substep of ``flight``, keeping a frame of each but the last if ``capture``."""
        pos, bodies, cameras, _, _, _ = flight.path()
        steps = len(pos)
        # MuJoCo's cam_quat is relative to the body, in OpenGL camera axes (camera_quat_in_body).
        relative = np.swapaxes(bodies, 1, 2) @ cameras @ _GL_TO_CV
        quat = np.zeros(4)
        for k in range(steps):
            mujoco.mju_mat2Quat(quat, bodies[k].ravel())
            self.data.mocap_pos[self._quad_mocap] = pos[k]
            self.data.mocap_quat[self._quad_mocap] = quat
            frame = capture and k < steps - 1
            if frame or k == steps - 1:
                mujoco.mju_mat2Quat(quat, relative[k].ravel())
                self.model.cam_quat[self._down_cam] = quat
            mujoco.mj_step(self.model, self.data)
            if frame:
                mujoco.mj_forward(self.model, self.data)
                self._substep_frames.append(self._composite(sensor_images=False))

    @property
    def flight_log(self) -> dict[str, np.ndarray]:
        """Substep times (s), positions, accelerations and body quaternions of the last flight (empty before one).

        Computed from the flight when first asked for, so steps that nobody logs pay nothing for it.
        """
        if self._flight_log is None:
            pos, bodies, _, _, times, acc = self._last_flight.path()
            quats = np.zeros((len(times), 4))
            for k in range(len(times)):
                mujoco.mju_mat2Quat(quats[k], bodies[k].ravel())
            self._flight_log = {"times": times.copy(), "position": pos, "acceleration": acc, "quat": quats}
        return self._flight_log

    def sensor_images(self) -> tuple[np.ndarray, np.ndarray]:
        """Render the downward camera now: ``(true depth (H, W) metres, ground-truth labels (H, W))``."""
        return self.sensor.images(self.data)

    def downward_rgb(self) -> np.ndarray:
        """Render the downward camera's RGB image now, (H, W, 3) uint8."""
        return self.sensor.rgb(self.data)

    @property
    def last_reading(self) -> SensorReading | None:
        """What the sensor returned at the last step (None after a reset, before the first step)."""
        return self._last_reading

    @property
    def shared_variance(self) -> np.ndarray:
        """Per landmark, the part of V its object shares over the episode (n,), m² (a bias state of the posterior)."""
        return self._shared.copy()

    @property
    def tracking(self) -> LandmarkTracking | None:
        """The RGB detector's landmark and bias tracker of this episode (None at presets with true labels)."""
        return self._tracking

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
        # The body's tilt from the vertical (the flight model's attitude), printed so it shows in videos.
        q = self.data.xquat[self._quad_body]
        tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2), -1.0, 1.0)))
        _label(chase, f"step {self.t}/{self.task.horizon}  tilt {tilt:4.1f} deg")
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


class FlightState:
    """The slowly varying states of one episode: hover disturbance, gimbal residual, navigation error.

    Drawn at reset from the env's seeded generator (stationary starts) and
    advanced by the flight's own time: the attitude states per substep, the
    navigation error per step (perception.pose, sim.mujoco.flight).
    """

    def __init__(self, rng: np.random.Generator, pose_error: PoseError, jitter: np.ndarray, residual: np.ndarray):
        self.rng = rng
        self.pose_error = pose_error
        self.jitter = jitter
        self.residual = residual
        self.commanded: np.ndarray | None = None
        self.duration = 0.0

    @classmethod
    def zero(cls) -> FlightState:
        """No error (before the first reset, and for the ideal sensor)."""
        return cls(np.random.default_rng(0), PoseError(np.zeros(3), np.zeros(3)), np.zeros(2), np.zeros(3))

    @classmethod
    def initial(cls, fidelity: FidelityConfig, rng: np.random.Generator) -> FlightState:
        """Stationary draws of every process."""
        pose_error = pose_error_init(fidelity.pose, rng)
        jitter = np.radians(fidelity.flight.attitude_jitter_std) * rng.standard_normal(2)
        residual = np.radians(fidelity.mount.residual_std) * rng.standard_normal(3)
        return cls(rng, pose_error, jitter, residual)

    def advance_pose(self, dt: float, fidelity: FidelityConfig) -> None:
        """Advance the navigation error by ``dt`` seconds."""
        self.pose_error = pose_error_step(self.pose_error, dt, fidelity.pose, self.rng)


class RenderedModel(SensorModel):
    """The sensor model of a MuJoCo preset as the task sees it: its own-pose process.

    The measurements come from the rendered chain (:meth:`LandmarkLocalizationMuJoCoEnv._sense`);
    the navigation error is the task's, drawn and advanced exactly as in the preset's 2-D twin.
    """

    def __init__(self, fidelity: FidelityConfig, altitude: float) -> None:
        self.name = fidelity.name
        self.pose = own_pose(fidelity, altitude)

    def sense(self, agent, landmarks, noise, draws, pose_error, slots) -> Reading:
        raise NotImplementedError("the MuJoCo environment senses through its rendered camera")
