"""``JointExplorationMuJoCo-v0``: the joint exploration task in the MuJoCo scene (docs/EXPLORATION.md, MuJoCo).

The scene is the landmark task's (ground, sun, quadrotor with its downward
camera, the library landmark objects as :mod:`sim.mujoco.scene` places them:
mocap bodies on the ground with a random heading) plus the layout's obstacle
blocks as meshes generated in code (:mod:`sim.mujoco.obstacle_meshes`: footprint
the layout's rectangle, height and roof shape drawn per block), rebuilt through
``mujoco.MjSpec`` at every reset. The 2-D area [0, 30]² keeps its coordinates on
the ground plane.

One step, for every fidelity preset of the landmark MuJoCo test
(:mod:`sim.mujoco.fidelity`: ``ideal``, ``realistic`` (default), ``harsh``):

1. *fly*: the quadrotor flies to x' = x + 3a with the preset's flight model
   (:func:`sim.mujoco.env.flight_path`: velocity profile, attitude from thrust, hover
   disturbance, gimbal residual or rigid camera); the navigation error advances;
2. *render* the downward depth and segmentation (and RGB for the RGB detector);
3. *landmarks*: :func:`sim.mujoco.fidelity.perceive` at the drone's estimated
   pose (segmentation errors or the RGB detector, stereo depth noise and
   dropout on landmark pixels, back-projected planar centres); a detection whose
   centre lies in the task's FoV around the estimated position is a measurement
   z with the preset's calibrated V (as ``LandmarkLocalizationMuJoCo-v0``);
4. *tiles*: the rest of the image gets the same stereo noise and dropout; every
   valid pixel that the segmentation does not claim for a landmark is
   back-projected at the *estimated* pose (:func:`obstacle_points`), and each
   tile whose centre lies in the FoV around the estimated position and holds
   enough points reads occupied where more than half of them stand more than
   the height threshold above the ground (z = 0 of the estimated pose, or the
   ground level found in the image where the navigation height is poor:
   :func:`ground_level`, :func:`tile_occupancy`); tiles hidden behind tall
   blocks (too few points) are not read.

The env is the 2-D one with its step's hooks filled in (``_on_move`` flies, ``_read``
renders and perceives into an :class:`~sim.exploration_task.ExplorationReading`), so the
readings enter the 2-D task's filters (:func:`sim.exploration_task.joint_update`: the
same Kalman updates, the same tile noise draws; the soft FoV, Ȳ, the reward and the
observation at the drone's *estimated* position, which equals the true one in 2-D
and at ``ideal``; the truth flies, renders and scores), so the observation, action
space, reward and ``info`` are
:class:`sim.exploration_env.JointExploration2DEnv`'s and a 2-D-trained policy
runs unchanged. Method: docs/METHOD.md §7 (sensor chain), §8 (joint task).

Why one module: the tile reading (ground level, occupancy, hidden tiles) exists only
for this env and works on the same rendered images and estimated pose as its step, so
the env and its image geometry are read together.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import mujoco
import numpy as np

from perception.association import LandmarkPrediction
from perception.camera import CameraPose, Intrinsics, backproject_pixels
from perception.depth import stereo_depth, valid_depth
from perception.detection import BACKGROUND
from perception.pose import estimated_camera_pose
from sim.exploration import (
    MapConfig,
    tiles_in_fov,
)
from sim.exploration_env import (
    ExplorationReading,
    JointExploration2DEnv,
    initial_state,
    joint_observation,
    render_map,
)
from sim.fov import in_fov
from sim.mujoco import assets
from sim.mujoco.catalog import CatalogEntry, resolve_objects
from sim.mujoco.config import SceneConfig
from sim.mujoco.env import SEG_COLOURS, FlightState, flight_path
from sim.mujoco.fidelity import FidelityConfig, SensorFrame, perceive, resolve_fidelity
from sim.mujoco.flight import (
    camera_quat_in_body,
    rotation_to_quat,
)
from sim.mujoco.obstacle_meshes import (
    OBSTACLE_SHAPES,
    ObstacleBlock,
    ObstacleMeshConfig,
    add_obstacles,
    sample_blocks,
)
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import add_landmarks, add_quadrotor, add_world, check_ground, compile_spec, new_spec
from sim.mujoco.sensor import LandmarkTracking, SensorChain

GROUND_REFERENCES = ("auto", "image", "pose")
"""Where the tile reading measures heights from (:class:`ObstacleReadingConfig`)."""

RESET_OPTIONS = ("obstacle_heights", "obstacle_shapes")
"""Keys ``reset(options=...)`` accepts beside the 2-D environment's: fix the blocks' heights or shapes."""


@dataclass(frozen=True)
class ObstacleReadingConfig:
    """How back-projected points become tile readings.

    Attributes:
        height_threshold: A point stands on an obstacle above this height, metres
            (below every roof point of the obstacle meshes, above most of the
            ground's depth noise after the per-tile vote).
        occupied_fraction: A tile reads occupied when more than this share of its
            points stand above ``height_threshold``.
        min_points_fraction: A tile is read only when it holds at least this share
            of the points a fully visible ground tile gets at nadir
            ((tile / ground sample distance)², 625 for the default camera); fewer
            means it is hidden (occlusion behind a tall block, dropout).
        ground_reference: Where heights are measured from: ``"pose"``, z = 0 of
            the estimated pose (the navigation height error shifts every point);
            ``"image"``, the ground level estimated in each image
            (:func:`ground_level`: wrong where a block fills the view); ``"auto"``,
            the pose where its height σ is at most ``max_pose_height_std`` (RTK),
            else the image (standard GNSS: σ 2.5 m would lift the whole ground
            above the threshold).
        ground_quantile: The quantile of the image's point heights that
            :func:`ground_level` takes as the ground's (the lowest surfaces seen).
        max_pose_height_std: The largest height σ of the navigation for which
            ``"auto"`` trusts the pose, metres.

    """

    height_threshold: float = 0.25
    occupied_fraction: float = 0.5
    min_points_fraction: float = 0.1
    ground_reference: str = "auto"
    ground_quantile: float = 0.15
    max_pose_height_std: float = 0.05

    def __post_init__(self) -> None:
        if self.ground_reference not in GROUND_REFERENCES:
            raise ValueError(
                f"ground_reference must be one of {list(GROUND_REFERENCES)}, got {self.ground_reference!r}"
            )
        if not (math.isfinite(self.ground_quantile) and 0.0 < self.ground_quantile < 0.5):
            raise ValueError(f"ground_quantile must be in (0, 0.5), got {self.ground_quantile!r}")
        if not (math.isfinite(self.max_pose_height_std) and self.max_pose_height_std >= 0):
            raise ValueError(f"max_pose_height_std must be >= 0 metres, got {self.max_pose_height_std!r}")
        if not (math.isfinite(self.height_threshold) and self.height_threshold > 0):
            raise ValueError(f"height_threshold must be > 0 metres, got {self.height_threshold!r}")
        for name in ("occupied_fraction", "min_points_fraction"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value < 1.0):
                raise ValueError(f"ObstacleReadingConfig.{name} must be in [0, 1), got {value!r}")


@dataclass(frozen=True)
class TileReading:
    """What the depth image says about the tiles (arrays over all n_m tiles).

    Attributes:
        occupancy: ±1 reading (−1 where not read).
        read: Tiles read (in the FoV around the estimated position, enough points).
        points: Back-projected points that fell in each tile.
        high: Of them, those above the height threshold.

    """

    occupancy: np.ndarray
    read: np.ndarray
    points: np.ndarray
    high: np.ndarray


def obstacle_points(depth: np.ndarray, labels: np.ndarray, intr: Intrinsics, pose: CameraPose) -> np.ndarray:
    """World points (k, 3) of the valid pixels no landmark claims, back-projected at ``pose``.

    Args:
        depth: Depth (H, W), metres; invalid pixels (0, non-finite) are skipped.
        labels: Perceived landmark id per pixel (H, W), :data:`~perception.detection.BACKGROUND` for none.
        intr: Intrinsics.
        pose: The camera pose back-projection uses (the drone's estimate).

    """
    rows, cols = np.nonzero(valid_depth(depth) & (np.asarray(labels) == BACKGROUND))
    return backproject_pixels(rows, cols, np.asarray(depth, dtype=float)[rows, cols], intr, pose)


def ground_level(heights: np.ndarray, depth_std: float, quantile: float) -> float:
    """The ground's height in one image, metres: the ``quantile`` of the point heights, de-biased.

    The ground is the lowest surface the camera sees; seen from above, a point's
    height error is its depth error, N(0, σ²) with σ the depth noise at the
    ground. So the q-quantile of the ground's points lies σ Φ⁻¹(q) below it, and
    ĝ = quantile_q(heights) − σ Φ⁻¹(q). Right while the ground covers more than
    q of the image; over a block that fills the view it returns the roof (and
    the reading then goes wrong, as a real one would). 0 for no points.
    """
    from scipy.stats import norm

    heights = np.asarray(heights, dtype=float)
    if heights.size == 0:
        return 0.0
    return float(np.quantile(heights, quantile) - depth_std * norm.ppf(quantile))


def tile_occupancy(
    points: np.ndarray,
    map_config: MapConfig,
    tiles: np.ndarray,
    config: ObstacleReadingConfig | None = None,
    min_points: int = 1,
    ground: float = 0.0,
) -> TileReading:
    """Occupancy of the candidate ``tiles`` (n_m,) bool from world points (k, 3), the ground at z = ``ground``.

    A candidate tile with at least ``min_points`` points is read; it reads occupied
    where more than ``occupied_fraction`` of its points stand more than
    ``height_threshold`` above the ground.
    """
    config = config or ObstacleReadingConfig()
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    side = map_config.side
    ij = np.floor(points[:, :2] / map_config.tile).astype(np.int64)
    inside = np.all((ij >= 0) & (ij < side), axis=1)
    # Row i <-> y in [i, i + 1), column j <-> x (sim.exploration.tile_centres).
    flat = ij[inside, 1] * side + ij[inside, 0]
    n_m = side * side
    total = np.bincount(flat, minlength=n_m)
    above = points[inside, 2] - ground > config.height_threshold
    high = np.bincount(flat, weights=above, minlength=n_m).astype(np.int64)
    read = np.asarray(tiles, dtype=bool) & (total >= max(int(min_points), 1))
    occupied = read & (high > config.occupied_fraction * total)
    return TileReading(np.where(occupied, 1.0, -1.0), read, total, high)


def build_exploration_scene(
    blocks: Sequence[ObstacleBlock],
    landmarks: np.ndarray,
    yaws: np.ndarray,
    objects: Sequence[CatalogEntry] | str = assets.LANDMARK_LIBRARY,
    config: SceneConfig | None = None,
    obstacle_config: ObstacleMeshConfig | None = None,
    ground: str = "checker",
) -> mujoco.MjSpec:
    """The landmark scene's world (its ``ground`` texture), quadrotor, landmarks (any catalog) and obstacles."""
    config = config or SceneConfig()
    spec = new_spec(config, "exploration_scene")
    add_world(spec, config, ground)
    add_quadrotor(spec, config, str(assets.library_mesh_path(assets.QUADROTOR_MESH)))
    add_landmarks(
        spec, resolve_objects(objects, scene=config), np.asarray(landmarks, dtype=float), np.asarray(yaws, dtype=float)
    )
    add_obstacles(spec, list(blocks), obstacle_config)
    return spec


class JointExplorationMuJoCoEnv(JointExploration2DEnv):
    """:class:`~sim.exploration_env.JointExploration2DEnv` sensed through the rendered downward camera.

    Args:
        fidelity: The sensor chain: a preset of :data:`sim.mujoco.fidelity.PRESETS`
            or a :class:`~sim.mujoco.fidelity.FidelityConfig` (None: ``realistic``).
        scene_config: The scene (camera altitude and resolution, ground size).
        obstacles: Height range and roof shapes of the obstacle meshes.
        reading: Height threshold and vote of the tile reading.
        objects: The object catalog the landmarks show (landmark j: ``objects[j % len]``): library
            names, mesh files or folders of them (:mod:`sim.mujoco.catalog`).
        object_footprint: Scale the catalog's mesh files to this largest planar extent, metres
            (None: their own sizes).
        ground: The ground's texture (:func:`sim.mujoco.scene.check_ground`; default the checker).
        render_mode: None or ``"rgb_array"`` (chase view, depth with the
            segmentation, estimated map side by side).
        **kwargs: The 2-D environment's task arguments (``rho``, ``config``, ...).

    ``reset(options=...)`` accepts the 2-D keys plus ``obstacle_heights`` (K,
    metres, within ``obstacles.height_range``) and ``obstacle_shapes`` (K names of
    :data:`~sim.mujoco.obstacle_meshes.OBSTACLE_SHAPES`). ``info`` of ``step`` adds
    ``tiles_read`` (tiles read this step), ``reading_errors`` (of them, those read
    other than their true occupancy), ``tiles_hidden`` (tiles in the FoV around the
    estimated position with too few points), ``pixel_counts`` and ``detected``
    (per landmark).

    Raises:
        ValueError: For obstacles taller than the camera's altitude allows, a height
            threshold above the lowest roof, a ground plane that does not cover the
            reachable positions, or bad task settings.

    """

    def __init__(
        self,
        fidelity: str | FidelityConfig | None = None,
        scene_config: SceneConfig | None = None,
        obstacles: ObstacleMeshConfig | None = None,
        reading: ObstacleReadingConfig | None = None,
        objects: Sequence[CatalogEntry] | str = assets.LANDMARK_LIBRARY,
        render_mode: str | None = None,
        object_footprint: float | None = None,
        ground: str = "checker",
        **kwargs: Any,
    ) -> None:
        if "sensor_model" in kwargs:
            raise TypeError(
                "JointExplorationMuJoCo-v0 reads through its rendered camera; sensor_model= is the 2-D env's"
            )
        super().__init__(render_mode=render_mode, **kwargs)
        self.fidelity = resolve_fidelity(fidelity)
        self.scene_config = sc = scene_config or SceneConfig()
        self.obstacle_config = obstacles or ObstacleMeshConfig()
        self.reading_config = reading or ObstacleReadingConfig()
        cam = sc.camera
        lo, hi = self.obstacle_config.height_range
        if hi >= cam.altitude - sc.znear:
            raise ValueError(f"obstacle heights must stay below the camera ({cam.altitude} m), got up to {hi} m")
        lowest = self.obstacle_config.lowest_roof_share * lo
        if self.reading_config.height_threshold >= lowest:
            threshold = self.reading_config.height_threshold
            raise ValueError(f"height_threshold {threshold} m must lie below the lowest roof ({lowest:.3g} m)")
        half = sc.ground_half_size
        p_lo, p_hi = self.config.position_range
        if max(abs(p_lo), abs(p_hi)) + cam.footprint_half_side > half:
            raise ValueError(f"the ground plane [-{half}, {half}]² does not cover the reachable positions")
        self._objects = resolve_objects(objects, object_footprint, sc)
        self.ground = check_ground(ground)
        """The ground's texture."""
        points_per_tile = (self.config.map.tile / cam.ground_sample_distance) ** 2
        self.min_points = max(1, math.ceil(self.reading_config.min_points_fraction * points_per_tile))
        """Fewest points a tile must hold to be read."""
        focal = self.scene_config.camera.resolution / 2.0 / math.tan(math.radians(cam.fovy_deg) / 2.0)
        self._ground_std = self.fidelity.depth_std(cam.altitude, focal)
        """Depth noise σ at the ground below the camera, metres (:func:`ground_level`)."""
        rc = self.reading_config
        self.ground_from_image = rc.ground_reference == "image" or (
            rc.ground_reference == "auto" and self.fidelity.pose.vertical_std > rc.max_pose_height_std
        )
        """Whether the tile reading takes the ground level from each image (else from the pose)."""
        self.blocks: list[ObstacleBlock] = []
        self._flight = FlightState.zero()
        self._true: np.ndarray | None = None
        self.renderer: OffscreenRenderer | None = None
        n = self.config.n_landmarks
        centre = np.full((n, 2), self.config.map.size / 2.0)
        self._build([], centre, np.zeros(n))
        self._last: dict[str, Any] = {}

    # -- the scene -------------------------------------------------------------------------
    def _build(self, blocks: list[ObstacleBlock], landmarks: np.ndarray, yaws: np.ndarray) -> None:
        """Compile the scene of this episode and (re)create the renderer and the sensor."""
        spec = build_exploration_scene(
            blocks, landmarks, yaws, self._objects, self.scene_config, self.obstacle_config, self.ground
        )
        self.model = compile_spec(spec)
        self.data = mujoco.MjData(self.model)
        if self.renderer is not None:
            self.renderer.close()
        sc = self.scene_config
        res = sc.camera.resolution
        self.renderer = OffscreenRenderer(self.model, max(res, sc.chase_width), max(res, sc.chase_height))
        n = self.config.n_landmarks
        calibrations = [self._objects[j % len(self._objects)].calibration for j in range(n)]
        self.sensor = SensorChain(self.renderer, sc.camera, self.fidelity, n, calibrations)
        self.intrinsics = self.sensor.intrinsics
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, assets.QUADROTOR_BODY)
        self._quad_mocap = int(self.model.body_mocapid[body])
        self._down_cam = self.sensor.camera_id
        self._chase_cam = camera_id(self.model, assets.CHASE_CAMERA)
        self._chase_option = groups_option(assets.CHASE_CAMERA_GROUPS)
        self._tracking: LandmarkTracking | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        options = dict(options or {})
        fixed = {k: options.pop(k) for k in RESET_OPTIONS if k in options}
        self._true = None
        obs, info = super().reset(seed=seed, options=options)
        ep = self._episode
        # Drawn after the 2-D episode, so that episode (layout, noise) is the 2-D one draw for draw.
        blocks = sample_blocks(self.np_random, ep.obstacles, self.obstacle_config)
        blocks = self._fix_blocks(blocks, fixed)
        yaws = self.np_random.uniform(0.0, 2.0 * np.pi, self.config.n_landmarks)
        rng = np.random.default_rng(self.np_random.integers(2**63))
        self._flight = FlightState.initial(self.fidelity, rng)
        # The belief (observation, soft FoV, reward) starts from where the robot believes it is.
        self._true = ep.agent.copy()
        self.state = initial_state(self._true + self.pose_error[:2], ep.mean, self.config, self.centres)
        obs, info = joint_observation(self.state, self.config, self.t), self._info_dict()
        self.blocks = blocks
        self._build(blocks, ep.landmarks, yaws)
        self._tracking = None  # the RGB detector's tracker, from μ₀ with its own spread (sample_episode)
        if self.fidelity.segmentation == "rgb_detector":
            self._tracking = LandmarkTracking(self.fidelity, self.sensor.colours, ep.mean, self.config.sensor.sigma**2,
                                              self.scene_config.camera.altitude,
                                              silhouettes=self.sensor.silhouettes)  # fmt: skip
        self.data.mocap_pos[self._quad_mocap] = [ep.agent[0], ep.agent[1], self.scene_config.camera.altitude]
        mujoco.mj_forward(self.model, self.data)
        self._last = {}
        return obs, info

    def _fix_blocks(self, blocks: list[ObstacleBlock], fixed: dict[str, Any]) -> list[ObstacleBlock]:
        k = len(blocks)
        if "obstacle_heights" in fixed:
            heights = np.asarray(fixed["obstacle_heights"], dtype=float).reshape(-1)
            lo, hi = self.obstacle_config.height_range
            if len(heights) != k or not np.all((heights >= lo) & (heights <= hi)):
                raise ValueError(f"options['obstacle_heights'] must be {k} heights in [{lo}, {hi}] m, got {heights}")
            blocks = [ObstacleBlock(b.rect, float(h), b.shape, b.seed) for b, h in zip(blocks, heights, strict=True)]
        if "obstacle_shapes" in fixed:
            shapes = list(fixed["obstacle_shapes"])
            if len(shapes) != k or any(s not in OBSTACLE_SHAPES for s in shapes):
                raise ValueError(f"options['obstacle_shapes'] must be {k} names of {list(OBSTACLE_SHAPES)}")
            blocks = [ObstacleBlock(b.rect, b.height, s, b.seed) for b, s in zip(blocks, shapes, strict=True)]
        return blocks

    @property
    def pose_error(self) -> np.ndarray:
        """The drone's navigation error now (6,): position (m), then roll, pitch, yaw (rad)."""
        e = self._flight.pose_error
        return np.r_[e.position, e.attitude]

    @property
    def true_agent(self) -> np.ndarray:
        """The quadrotor's true planar position (2,); ``state.agent`` is its estimate."""
        return self.state.agent if self._true is None else self._true

    def camera_pose(self) -> CameraPose:
        """The downward camera's true pose now."""
        return self.sensor.pose(self.data)

    def estimated_camera_pose(self) -> CameraPose:
        """The camera pose the drone believes it has now (true pose with the navigation error)."""
        return estimated_camera_pose(self.camera_pose(), self._flight.pose_error, self._flight.commanded)

    # -- one step: fly, render, perceive, filter -------------------------------------------------
    def fly(self, target: np.ndarray) -> None:
        """Fly the quadrotor to ``target`` (x, y) with the preset's flight model (:func:`flight_path`)."""
        f, sc = self._flight, self.scene_config
        start = self.data.mocap_pos[self._quad_mocap].copy()
        goal = np.array([target[0], target[1], sc.camera.altitude])
        pos, bodies, cameras, duration = flight_path(start, goal, self.fidelity, f, sc.substeps)[:4]
        for k in range(sc.substeps):
            self.data.mocap_pos[self._quad_mocap] = pos[k]
            self.data.mocap_quat[self._quad_mocap] = rotation_to_quat(bodies[k])
            mujoco.mj_step(self.model, self.data)
        self.model.cam_quat[self._down_cam] = camera_quat_in_body(bodies[-1], cameras[-1])
        mujoco.mj_forward(self.model, self.data)
        f.advance_pose(duration, self.fidelity)
        f.duration = duration

    def sense(self) -> dict[str, Any]:
        """Render the downward camera now and perceive landmarks and tiles (see the module docstring)."""
        cfg, f, sensor, intr = self.fidelity, self._flight, self.sensor, self.intrinsics
        res = self.scene_config.camera.resolution
        depth, labels = self.renderer.depth_and_segmentation(
            self.data, self._down_cam, res, res, sensor.option, sensor.geom_labels
        )
        rgb = sensor.rgb(self.data) if cfg.segmentation == "rgb_detector" else None
        frame = SensorFrame(depth, labels, rgb, sensor.pose(self.data), f.commanded, intr)
        if self._tracking is not None:
            prediction = self._tracking.prediction(f.duration)
        else:  # only the RGB detector is told the landmarks
            prediction = LandmarkPrediction.independent(self.state.mean, 1.0 / np.sqrt(self.state.info.min(axis=1)))
        det, noisy, seen = perceive(frame, f.pose_error, prediction, cfg, f.rng, reach=sensor.reach)
        if self._tracking is not None:
            self._tracking.fuse(det, sensor.image_variance(det))
        # perceive corrupts only the pixels it gave to landmarks; the rest gets the same stereo noise and dropout.
        rest = (seen == BACKGROUND) & valid_depth(noisy)
        noisy = stereo_depth(noisy, cfg.depth, intr.fx, f.rng, where=rest)
        estimate = estimated_camera_pose(frame.camera, f.pose_error, f.commanded)
        here = estimate.position[:2]
        candidates = tiles_in_fov(here, self.centres, self.config.sensor)
        points = obstacle_points(noisy, seen, intr, estimate)
        rc = self.reading_config
        ground = 0.0
        if self.ground_from_image:
            ground = ground_level(points[:, 2], self._ground_std, rc.ground_quantile)
        tiles = tile_occupancy(points, self.config.map, candidates, rc, self.min_points, ground)
        measured = det.detected & in_fov(here, det.centres, self.config.sensor)
        variance = sensor.image_variance(det) + cfg.pose_variance(self.scene_config.camera.altitude)
        return {
            "detection": det,
            "measured": measured,
            "variance": variance,
            "tiles": tiles,
            "hidden": candidates & ~tiles.read,
            "ground": ground,
            "depth": noisy,
            "labels": seen,
        }

    def _on_move(self, true: np.ndarray) -> None:
        self._true = true
        self.fly(true)

    def _believed(self, true: np.ndarray) -> np.ndarray:
        return true + self.pose_error[:2]

    def _read(self, true: np.ndarray) -> tuple[ExplorationReading, dict[str, Any]]:
        ep = self._episode
        self._last = got = self.sense()
        det, tiles = got["detection"], got["tiles"]
        reading = ExplorationReading(
            det.centres, got["measured"], tiles.occupancy + ep.map_noise[self.t], tiles.read, got["variance"][:, None]
        )
        return reading, {
            "tiles_read": int(tiles.read.sum()),
            "reading_errors": int(np.sum(tiles.read & (tiles.occupancy != ep.occupancy))),
            "tiles_hidden": int(got["hidden"].sum()),
            "pixel_counts": det.pixels.copy(),
            "detected": det.detected.copy(),
        }

    # -- frames ----------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """Chase view | downward depth (landmark segmentation in colour, dropped pixels black) | map, one RGB frame."""
        if self.render_mode != "rgb_array" or self._episode is None:
            return None
        sc = self.scene_config
        chase = self.renderer.rgb(self.data, self._chase_cam, sc.chase_width, sc.chase_height, self._chase_option)
        if self._last:
            depth, labels = self._last["depth"], self._last["labels"]
        else:
            res = sc.camera.resolution
            depth, labels = self.renderer.depth_and_segmentation(
                self.data, self._down_cam, res, res, self.sensor.option, self.sensor.geom_labels
            )
        altitude = sc.camera.altitude
        scaled = np.clip((altitude - depth) / self.obstacle_config.height_range[1], 0.0, 1.0)
        depth_img = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)[..., ::-1].copy()
        fg = labels != BACKGROUND
        depth_img[fg] = SEG_COLOURS[labels[fg] % len(SEG_COLOURS)]
        depth_img[~valid_depth(depth)] = 0  # dropped pixels black
        h = chase.shape[0]
        depth_img = cv2.resize(depth_img, (h, h), interpolation=cv2.INTER_NEAREST)
        map_img = cv2.resize(render_map(self.state, self._episode, self.config), (h, h))
        frame = np.concatenate([chase, depth_img, map_img], axis=1)
        text = f"step {self.t}/{self.config.horizon}  {self.fidelity.name}"
        cv2.putText(frame, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
        return np.ascontiguousarray(frame)

    def close(self) -> None:
        renderer = getattr(self, "renderer", None)
        if renderer is not None:
            renderer.close()
            self.renderer = None
        super().close()
