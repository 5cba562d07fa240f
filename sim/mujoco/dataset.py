"""The frames of a labelled RGB-D dataset of an authored scene: render, label and describe one view.

:class:`DatasetRenderer` builds the scene that :mod:`sim.mujoco.authoring` wrote
(objects, distractors, ground, terrain) and renders the downward camera from a
view: RGB, depth along the optical axis and instance ids, with the frame's
BOP-like record (camera intrinsics and pose, every object's pose and visible
pixels). The command that writes datasets around it, and the format, are
:mod:`policies.experiments.render_dataset`.

On a flat ground a frame whose view lies inside the ground's central square draws
that square alone (:func:`sim.mujoco.scene.add_view_floor` for RGB, the sensor
floor for depth and ids) instead of the whole ground, whose grid quads are most of
a software rasterizer's time at small images: depth, ids and the records are the
same, the RGB equals the whole ground's to rounding of the plane's vertices (at most
1 DN, at about 0.02 % of the pixels). The environment's own images are not affected.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import mujoco
import numpy as np

from perception.camera import CameraPose, Intrinsics, intrinsics_from_fovy
from perception.depth import stereo_depth, valid_depth
from perception.rgb_detector import add_rgb_noise
from sim.mujoco import assets
from sim.mujoco.authoring import AuthoredScene
from sim.mujoco.catalog import resolve_objects
from sim.mujoco.config import CameraConfig, SceneConfig
from sim.mujoco.fidelity import FidelityConfig
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import PLANE_THICKNESS, add_view_floor, build_scene, compile_spec, plane_cell
from sim.mujoco.sensor import view_inside_square
from sim.mujoco.terrain import terrain_heights

MM_PER_M = 1000.0
"""Depth PNGs and translations are in millimetres (BOP)."""
DEPTH_SCALE = 1.0
"""BOP's ``depth_scale``: a depth PNG value times it is millimetres."""
VIEW_MARGIN = 1.0
"""How far beyond the objects' bounding square the camera positions reach, metres."""


class DatasetRenderer:
    """The scene of a folder ``author_scene`` wrote, ready to render frames of it.

    Args:
        scene: The authored scene.
        width: Image width, pixels.
        height: Image height, pixels.
        fidelity: Preset whose depth and RGB noise the images get (``ideal``: none).
        scene_config: Camera altitude and field of view (default: the environment's).

    """

    def __init__(
        self,
        scene: AuthoredScene,
        width: int,
        height: int,
        fidelity: str = "ideal",
        scene_config: SceneConfig | None = None,
    ) -> None:
        base = scene_config or SceneConfig()
        # The offscreen buffer is sized from the camera resolution: the larger side. No chase view is
        # rendered here, so the buffer is no larger than the frame (a larger one slows every pass on llvmpipe).
        size = max(width, height, base.camera.resolution)
        camera = CameraConfig(base.camera.altitude, base.camera.footprint_half_side, size)
        self.scene_config = replace(base, camera=camera, chase_width=size, chase_height=size)
        self.scene = scene
        self.width, self.height = width, height
        self.fidelity = FidelityConfig.preset(fidelity)
        landmarks = resolve_objects(list(scene.objects), scene=self.scene_config)
        own = {(o.name, o.file): o for o in landmarks}
        distractors = []
        if scene.distractor_objects:
            found = resolve_objects(
                list(scene.distractor_objects), scene=self.scene_config, palette=assets.DISTRACTOR_RGBA
            )
            distractors = [own.get((o.name, o.file), o) for o in found]
        positions = np.asarray(scene.landmarks, dtype=float)
        spec = build_scene(
            landmarks,
            positions,
            self.scene_config,
            np.asarray(scene.yaws, dtype=float),
            ground=scene.ground,
            terrain=scene.terrain,
            distractor_objects=distractors,
            distractor_positions=np.asarray(scene.distractors, dtype=float).reshape(-1, 2),
            distractor_yaws=np.asarray(scene.distractor_yaws, dtype=float),
        )
        floors = (scene.terrain is None or scene.terrain.flat) and add_view_floor(spec, self.scene_config)
        self.model = compile_spec(spec)
        self.data = mujoco.MjData(self.model)
        self.renderer = OffscreenRenderer(self.model, width, height)
        self.camera = camera_id(self.model, assets.DOWN_CAMERA)
        self.option = groups_option(assets.DOWN_CAMERA_GROUPS)
        self._floor_options: tuple[mujoco.MjvOption, mujoco.MjvOption] | None = None
        self._floor_reach = 0.0
        if floors:
            # Inside the floors' inner cells (a whole cell in from their edge) they are drawn as the ground is.
            def floor(group: int) -> mujoco.MjvOption:
                return groups_option([group if g == assets.GROUP_WORLD else g for g in assets.DOWN_CAMERA_GROUPS])

            self._floor_options = (floor(assets.GROUP_VIEW_FLOOR), floor(assets.GROUP_SENSOR_FLOOR))
            cell = plane_cell(self.scene_config.ground_half_size, PLANE_THICKNESS)
            self._floor_reach = self.scene_config.sensor_floor_half_size - 2.0 * cell
        half_tan = np.tan(np.radians(float(self.model.cam_fovy[self.camera])) / 2.0)
        self._half_tans = (float(half_tan * width / height), float(half_tan))
        self.intrinsics: Intrinsics = intrinsics_from_fovy(camera.fovy_deg, width, height)
        self.objects = self._instances(landmarks, distractors)
        places = np.array([o["xy"] for o in self.objects], dtype=float).reshape(-1, 2)
        heights = np.zeros(len(places))
        if scene.terrain is not None:  # the objects stand on the rendered surface, as in the environment
            heights = terrain_heights(scene.terrain, self.scene_config.ground_half_size, places)
        for k, obj in enumerate(self.objects):
            obj["z"] = float(heights[k])
            body = self.model.body(obj["geom"].removesuffix("_visual"))
            self.data.mocap_pos[self.model.body_mocapid[body.id], 2] = obj["z"]
        self.labels = np.full(self.model.ngeom, -1, dtype=np.int32)
        for k, obj in enumerate(self.objects):
            self.labels[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, obj["geom"])] = k
        self._quad = int(self.model.body_mocapid[self.model.body(assets.QUADROTOR_BODY).id])
        everything = np.concatenate([positions, np.asarray(scene.distractors, dtype=float).reshape(-1, 2)])
        self.centre = 0.5 * (everything.min(axis=0) + everything.max(axis=0))
        self.half = 0.5 * float((everything.max(axis=0) - everything.min(axis=0)).max()) + VIEW_MARGIN
        mujoco.mj_forward(self.model, self.data)

    def _instances(self, landmarks: list, distractors: list) -> list[dict[str, Any]]:
        scene = self.scene
        out = []
        for j, (xy, yaw) in enumerate(zip(scene.landmarks, scene.yaws, strict=True)):
            obj = landmarks[j % len(landmarks)]
            out.append({"name": obj.name, "kind": "landmark", "geom": assets.landmark_geom(j), "xy": xy, "yaw": yaw})
        for k, (xy, yaw) in enumerate(zip(scene.distractors, scene.distractor_yaws, strict=True)):
            obj = distractors[k % len(distractors)]
            out.append(
                {"name": obj.name, "kind": "distractor", "geom": assets.distractor_geom(k), "xy": xy, "yaw": yaw}
            )
        return out

    views: np.ndarray | None = None
    """Fixed camera positions (frames, 2), metres, with heading 0 (``--along-policy``); None: drawn."""

    def view(self, seed: int, index: int) -> tuple[np.ndarray, float]:
        """Camera position (3,) and heading (rad) of frame ``index``."""
        if self.views is not None:
            xy = self.views[index]
            return np.array([xy[0], xy[1], self.scene_config.camera.altitude]), 0.0
        rng = np.random.default_rng([seed, index])
        xy = self.centre + rng.uniform(-self.half, self.half, 2)
        return np.array([xy[0], xy[1], self.scene_config.camera.altitude]), float(rng.uniform(0.0, 2.0 * np.pi))

    def render(self, seed: int, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Frame ``index``: ``(rgb (H, W, 3) uint8, depth (H, W) m, instance ids (H, W) uint16, JSON record)``."""
        position, yaw = self.view(seed, index)
        self.data.mocap_pos[self._quad] = position
        self.data.mocap_quat[self._quad] = [np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)]
        mujoco.mj_forward(self.model, self.data)
        w, h = self.width, self.height
        rgb_option = depth_option = self.option
        cam = self.camera
        if self._floor_options is not None and view_inside_square(
            self.data.cam_xpos[cam], self.data.cam_xmat[cam], *self._half_tans, self._floor_reach
        ):
            rgb_option, depth_option = self._floor_options
        rgb = self.renderer.rgb(self.data, cam, w, h, rgb_option)
        depth, ids = self.renderer.depth_and_segmentation(self.data, cam, w, h, depth_option, self.labels)
        if self.fidelity.name != "ideal":
            rng = np.random.default_rng([seed, index, 1])
            rgb = add_rgb_noise(rgb, self.fidelity.detector.rgb_noise_std, rng)
            depth = stereo_depth(depth, self.fidelity.depth, self.intrinsics.fx, rng)
        mask = (ids + 1).astype(np.uint16)
        pose = CameraPose.from_opengl(self.data.cam_xpos[self.camera], self.data.cam_xmat[self.camera])
        return rgb, depth, mask, self.record(pose, ids, position, yaw)

    def record(self, pose: CameraPose, ids: np.ndarray, position: np.ndarray, yaw: float) -> dict[str, Any]:
        """The frame's BOP-like JSON (see the module docstring)."""
        intr = self.intrinsics
        r_w2c = pose.rotation.T
        t_w2c = -r_w2c @ pose.position
        counts = np.bincount(ids[ids >= 0].ravel(), minlength=len(self.objects))
        objects = []
        for k, obj in enumerate(self.objects):
            c, s = np.cos(obj["yaw"]), np.sin(obj["yaw"])
            r_m2w = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            t_m2w = np.array([obj["xy"][0], obj["xy"][1], obj["z"]])
            objects.append(
                {
                    "obj_name": obj["name"],
                    "kind": obj["kind"],
                    "mask_id": k + 1,
                    "cam_R_m2c": (r_w2c @ r_m2w).ravel().tolist(),
                    "cam_t_m2c": (MM_PER_M * (r_w2c @ t_m2w + t_w2c)).tolist(),
                    "world_t": t_m2w.tolist(),
                    "world_yaw": float(obj["yaw"]),
                    "px_count_visib": int(counts[k]),
                }
            )
        return {
            "cam_K": [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0],
            "width": self.width,
            "height": self.height,
            "depth_scale": DEPTH_SCALE,
            "cam_R_w2c": r_w2c.ravel().tolist(),
            "cam_t_w2c": (MM_PER_M * t_w2c).tolist(),
            "camera_world": position.tolist(),
            "camera_yaw": yaw,
            "objects": objects,
        }

    def close(self) -> None:
        """Free the GL context."""
        self.renderer.close()


def depth_png(depth: np.ndarray) -> np.ndarray:
    """Depth in metres as 16-bit millimetres (0 where invalid or beyond 65.535 m)."""
    mm = np.where(valid_depth(depth), np.rint(np.asarray(depth, dtype=float) * MM_PER_M / DEPTH_SCALE), 0.0)
    return np.where(mm <= np.iinfo(np.uint16).max, mm, 0).astype(np.uint16)
