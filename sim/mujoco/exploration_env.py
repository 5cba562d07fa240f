"""``JointExplorationMuJoCo-v0``: the joint exploration task in the MuJoCo scene (docs/EXPLORATION.md).

The scene is the landmark task's (ground, sun, quadrotor with its downward camera,
built by :mod:`sim.mujoco.scene`, imported read-only) extended here through
``mujoco.MjSpec`` with the obstacle blocks as box geoms of height
:data:`OBSTACLE_HEIGHT`. The 2-D area [0, 30]² keeps its coordinates on the ground
plane. At every step the quadrotor flies to x' = x + 3a, renders the downward depth
image, back-projects every pixel (:func:`perception.camera.backproject_pixels`) and
reads each tile inside the hard FoV as occupied where more than half of its
points stand above the ground by more than :data:`HEIGHT_THRESHOLD`
(:func:`tile_occupancy`). That reading replaces the true occupancy in the 2-D
task's tile measurement z = m + v (same noise draws, same Kalman filter), so the
two environments differ only in what the camera sees. Everything else (landmarks,
Ȳ, reward, observation, info) is :class:`sim.exploration_env.JointExploration2DEnv`:
the same interface, so a policy trained in 2-D runs unchanged. Method:
docs/METHOD.md §8.
"""

from __future__ import annotations

from typing import Any

import cv2
import mujoco
import numpy as np

from perception.camera import CameraPose, backproject_pixels, intrinsics_from_fovy
from perception.noise import DepthNoise
from sim.dynamics import move
from sim.exploration import MapConfig, tiles_in_fov
from sim.exploration_env import JointExploration2DEnv, render_map
from sim.mujoco import assets as A
from sim.mujoco.config import SceneConfig
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import add_quadrotor, add_world, compile_spec, new_spec

OBSTACLE_HEIGHT = 1.0
"""Height of the obstacle boxes, metres (well below the 6 m flight altitude)."""

HEIGHT_THRESHOLD = 0.25
"""A back-projected point stands on an obstacle above this height, metres (≫ the 2 cm depth noise)."""

OCCUPIED_FRACTION = 0.5
"""A tile reads occupied when more than this share of its back-projected points stand above the threshold."""

MAX_BLOCKS = 8
"""Box geoms the scene holds; a layout uses the first K, the rest are parked below the ground."""

PARKED_Z = -50.0
"""Height of unused boxes: under the ground plane, so no camera sees them."""

OBSTACLE_RGBA = (0.55, 0.45, 0.35, 1.0)
"""Colour of the obstacle boxes."""

DEPTH_NOISE = DepthNoise(std=0.02)
"""Depth noise, as the landmark task's MuJoCo sensor default (sim.mujoco.config.MuJoCoSensorConfig)."""


def obstacle_geom(k: int) -> str:
    """Name of the k-th obstacle box geom."""
    return f"obstacle_{k}"


def build_exploration_scene(config: SceneConfig | None = None, max_blocks: int = MAX_BLOCKS) -> mujoco.MjSpec:
    """The landmark scene's world and quadrotor plus ``max_blocks`` parked obstacle boxes (no landmarks)."""
    config = config or SceneConfig()
    spec = new_spec(config, "exploration_scene")
    add_world(spec, config)
    add_quadrotor(spec, config, str(A.library_mesh_path(A.QUADROTOR_MESH)))
    spec.add_material(name="obstacle", rgba=list(OBSTACLE_RGBA))
    for k in range(max_blocks):
        spec.worldbody.add_geom(
            name=obstacle_geom(k),
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.5, 0.5, 0.5],
            pos=[0.0, 0.0, PARKED_Z],
            material="obstacle",
            group=A.GROUP_WORLD,
            contype=0,
            conaffinity=0,
        )
    return spec


def place_obstacles(model: mujoco.MjModel, geom_ids: np.ndarray, obstacles: np.ndarray, height: float) -> None:
    """Resize and move the boxes to the rectangles ``obstacles`` (K, 4); park the others.

    Raises:
        ValueError: If the layout has more blocks than the scene's boxes.

    """
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 4)
    if len(obstacles) > len(geom_ids):
        raise ValueError(f"the scene holds {len(geom_ids)} obstacle boxes, the layout has {len(obstacles)}")
    for k, gid in enumerate(geom_ids):
        if k < len(obstacles):
            x0, y0, x1, y1 = obstacles[k]
            model.geom_pos[gid] = [(x0 + x1) / 2, (y0 + y1) / 2, height / 2]
            model.geom_size[gid] = [(x1 - x0) / 2, (y1 - y0) / 2, height / 2]
        else:
            model.geom_pos[gid] = [0.0, 0.0, PARKED_Z]
            model.geom_size[gid] = [0.5, 0.5, 0.5]
        # The renderer culls geoms by their bounding radius: keep it the box's.
        model.geom_rbound[gid] = float(np.linalg.norm(model.geom_size[gid]))


def tile_occupancy(
    points: np.ndarray,
    map_config: MapConfig,
    tiles: np.ndarray,
    threshold: float = HEIGHT_THRESHOLD,
    fraction: float = OCCUPIED_FRACTION,
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy of the ``tiles`` from back-projected points.

    Args:
        points: World points (k, 3), metres (ground at z = 0).
        map_config: The tiled map (area [0, size]², tile side).
        tiles: Which tiles to read (n_m,) bool.
        threshold: Height above the ground of an obstacle point, metres.
        fraction: Share of a tile's points above ``threshold`` that reads occupied.

    Returns:
        ``(occupancy, points_per_tile)``: ±1 (n_m,) (−1 for tiles not read or
        without points) and the number of points that fell in each tile.

    """
    side = map_config.side
    ij = np.floor(points[:, :2] / map_config.tile).astype(np.int64)
    inside = np.all((ij >= 0) & (ij < side), axis=1)
    # Row i <-> y in [i, i + 1), column j <-> x (sim.exploration.tile_centres).
    flat = ij[inside, 1] * side + ij[inside, 0]
    n_m = side * side
    total = np.bincount(flat, minlength=n_m)
    high = np.bincount(flat, weights=(points[inside, 2] > threshold).astype(float), minlength=n_m)
    occupied = tiles & (total > 0) & (high > fraction * np.maximum(total, 1))
    return np.where(occupied, 1.0, -1.0), total


class JointExplorationMuJoCoEnv(JointExploration2DEnv):
    """:class:`~sim.exploration_env.JointExploration2DEnv` whose tiles are read from rendered depth.

    Args:
        scene_config: The scene (camera altitude and resolution, ground size).
        obstacle_height: Height of the obstacle boxes, metres.
        height_threshold: See :func:`tile_occupancy`.
        depth_noise: Gaussian depth noise of the camera.
        render_mode: None or ``"rgb_array"`` (chase view, depth and map side by side).
        **kwargs: The 2-D environment's task arguments (``rho``, ``config``, ...).

    ``info`` adds ``tiles_read`` (tiles read from depth this step) and
    ``reading_errors`` (of them, those read other than their true occupancy).

    """

    def __init__(
        self,
        scene_config: SceneConfig | None = None,
        obstacle_height: float = OBSTACLE_HEIGHT,
        height_threshold: float = HEIGHT_THRESHOLD,
        depth_noise: DepthNoise = DEPTH_NOISE,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(render_mode=render_mode, **kwargs)
        self.scene_config = scene_config or SceneConfig()
        cam = self.scene_config.camera
        if not 0.0 < obstacle_height < cam.altitude - self.scene_config.znear:
            raise ValueError(f"obstacle_height must be in (0, {cam.altitude}) metres, got {obstacle_height!r}")
        if not 0.0 < height_threshold < obstacle_height:
            raise ValueError(f"height_threshold must be in (0, obstacle_height), got {height_threshold!r}")
        half = self.scene_config.ground_half_size
        lo, hi = self.config.position_range
        if max(abs(lo), abs(hi)) + cam.footprint_half_side > half:
            raise ValueError(f"the ground plane [-{half}, {half}]² does not cover the reachable positions")
        self.obstacle_height = obstacle_height
        self.height_threshold = height_threshold
        self.depth_noise = depth_noise
        max_blocks = max(MAX_BLOCKS, self.config.map.blocks[1])
        self.model = compile_spec(build_exploration_scene(self.scene_config, max_blocks))
        self.data = mujoco.MjData(self.model)
        self._box_ids = np.array(
            [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, obstacle_geom(k)) for k in range(max_blocks)]
        )
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, A.QUADROTOR_BODY)
        self._quad_mocap = int(self.model.body_mocapid[body])
        self._down_cam = camera_id(self.model, A.DOWN_CAMERA)
        self._chase_cam = camera_id(self.model, A.CHASE_CAMERA)
        self._down_option = groups_option(A.DOWN_CAMERA_GROUPS)
        self._chase_option = groups_option(A.CHASE_CAMERA_GROUPS)
        res = cam.resolution
        self.intrinsics = intrinsics_from_fovy(cam.fovy_deg, res, res)
        self._rows, self._cols = np.indices((res, res)).reshape(2, -1)
        sc = self.scene_config
        self.renderer = OffscreenRenderer(self.model, max(res, sc.chase_width), max(res, sc.chase_height))
        self._depth_rng = np.random.default_rng(0)
        self.last_depth: np.ndarray | None = None
        self._last_read = (0, 0)

    # -- the scene -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        place_obstacles(self.model, self._box_ids, self._episode.obstacles, self.obstacle_height)
        # Depth noise from its own generator, seeded by the episode's, so the episode's draws stay the 2-D ones.
        self._depth_rng = np.random.default_rng(int(self.np_random.integers(2**63)))
        self._fly_to(self.state.agent)
        self.last_depth = None
        self._last_read = (0, 0)
        return obs, info

    def _fly_to(self, xy: np.ndarray) -> None:
        self.data.mocap_pos[self._quad_mocap] = [xy[0], xy[1], self.scene_config.camera.altitude]
        mujoco.mj_forward(self.model, self.data)

    def camera_pose(self) -> CameraPose:
        """The downward camera's pose now."""
        return CameraPose.from_opengl(self.data.cam_xpos[self._down_cam], self.data.cam_xmat[self._down_cam])

    def depth_image(self) -> np.ndarray:
        """The downward camera's metric depth now (H, W), metres, depth noise added."""
        res = self.scene_config.camera.resolution
        depth = self.renderer.depth(self.data, self._down_cam, res, res, self._down_option).astype(float)
        if self.depth_noise.enabled:
            depth = depth + self.depth_noise.std_at(depth) * self._depth_rng.standard_normal(depth.shape)
        return depth

    def read_tiles(self, tiles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Render from where the quadrotor is and read the ``tiles`` (see :func:`tile_occupancy`)."""
        depth = self.depth_image()
        self.last_depth = depth
        points = backproject_pixels(self._rows, self._cols, depth.ravel(), self.intrinsics, self.camera_pose())
        return tile_occupancy(points, self.config.map, tiles, self.height_threshold)

    def _tile_readings(self, action: np.ndarray) -> np.ndarray:
        # The same move as sim.exploration_env.joint_step (no motion noise), so the camera sees
        # from where the step measures.
        agent = move(self.state.agent, action, self.config.action_scale, 0.0)
        self._fly_to(agent)
        seen = tiles_in_fov(agent, self.centres, self.config.sensor)
        reading, _ = self.read_tiles(seen)
        truth = self._episode.occupancy
        self._last_read = (int(seen.sum()), int(np.sum(seen & (reading != truth))))
        return np.where(seen, reading, truth)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        info["tiles_read"], info["reading_errors"] = self._last_read
        return obs, reward, terminated, truncated, info

    # -- frames ----------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """Chase view | downward depth | estimated map, one RGB frame (for the video)."""
        if self.render_mode != "rgb_array" or self._episode is None:
            return None
        sc = self.scene_config
        chase = self.renderer.rgb(self.data, self._chase_cam, sc.chase_width, sc.chase_height, self._chase_option)
        depth = self.last_depth if self.last_depth is not None else self.depth_image()
        altitude = sc.camera.altitude
        scaled = np.clip((altitude - depth) / (1.5 * self.obstacle_height), 0.0, 1.0)
        depth_img = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)[..., ::-1]
        h = chase.shape[0]
        depth_img = cv2.resize(depth_img, (h, h), interpolation=cv2.INTER_NEAREST)
        map_img = cv2.resize(render_map(self.state, self._episode, self.config), (h, h))
        frame = np.concatenate([chase, depth_img, map_img], axis=1)
        cv2.putText(
            frame, f"step {self.t}/{self.config.horizon}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1
        )
        return np.ascontiguousarray(frame)

    def close(self) -> None:
        renderer = getattr(self, "renderer", None)
        if renderer is not None:
            renderer.close()
            self.renderer = None
        super().close()
