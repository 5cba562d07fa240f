"""Scene authoring with ``mujoco.MjSpec``: ground, sun, quadrotor, landmarks.

One builder serves the environment (in memory, library meshes), the committed
``assets/`` files and ``scripts/author_scene.py`` (user meshes written to disk),
so every variant is generated, none hand-copied. The world is kinematic: the
quadrotor and the landmarks are mocap bodies that the environment places, and
contacts are disabled because nothing in the task touches anything.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.mujoco import assets as A
from sim.mujoco.config import SceneConfig

GROUND_RGB = ((0.42, 0.50, 0.36), (0.36, 0.44, 0.31))
"""The two grass tones of the ground checker."""
GROUND_TEXTURE_PX = 512
"""Ground checker texture size, pixels."""
GROUND_TILE = 2.0
"""Ground checker tile, metres (so the camera sees texture at every position)."""
QUADROTOR_RGBA = (0.85, 0.10, 0.10, 1.0)
"""The quadrotor is red, as the agent box of the paper's Unity figure."""
PLANE_THICKNESS = 0.1
"""Third size of the ground plane geom (the grid spacing of MuJoCo's plane rendering), metres."""
TRAIL_RGBA = (1.0, 0.85, 0.1, 1.0)
"""Colour of the trajectory drawn in the chase view."""


@dataclass(frozen=True)
class LandmarkObject:
    """A landmark's mesh as the scene refers to it.

    Attributes:
        name: Mesh asset name.
        file: Mesh file, absolute or relative to the scene's mesh folder.
        rgba: Colour.
        watertight: Closed mesh (solid inertia) or not (shell inertia).

    """

    name: str
    file: str
    rgba: tuple[float, float, float, float]
    watertight: bool = True


def library_objects(names: Sequence[str] = A.LANDMARK_LIBRARY) -> list[LandmarkObject]:
    """The committed library objects, with absolute mesh paths.

    Raises:
        ValueError: For no names, a name outside :data:`~sim.mujoco.assets.LANDMARK_LIBRARY`
            (the quadrotor is no landmark) or a missing mesh file (run ``scripts/make_assets.py``).

    """
    if isinstance(names, str):
        raise ValueError(f"objects must be a list of library object names, got the string {names!r}")
    names = list(names)
    if not names:
        raise ValueError(f"give at least one landmark object; choose from {list(A.LANDMARK_LIBRARY)}")
    unknown = [n for n in names if n not in A.LANDMARK_LIBRARY]
    if unknown:
        raise ValueError(f"unknown library object(s) {unknown}; choose landmarks from {list(A.LANDMARK_LIBRARY)}")
    objects = []
    for name in names:
        path = A.library_mesh_path(name)
        if not path.is_file():
            raise ValueError(f"library mesh {path} is missing; run `python scripts/make_assets.py`")
        objects.append(LandmarkObject(name, str(path), A.LANDMARK_RGBA[name]))
    return objects


def check_layout(positions: np.ndarray, n_objects: int | None = None, ground_half_size: float | None = None) -> None:
    """Validate landmark positions (n, 2).

    Raises:
        ValueError: For a wrong shape, non-finite values, or positions off the ground.

    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 2 or len(positions) < 1:
        raise ValueError(f"landmark layout must be an Nx2 array of [x, y] with N >= 1, got shape {positions.shape}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("landmark layout must be finite")
    if n_objects is not None and n_objects < 1:
        raise ValueError("a scene needs at least one landmark object")
    if ground_half_size is not None and np.any(np.abs(positions) > ground_half_size):
        raise ValueError(f"landmark layout leaves the ground plane [-{ground_half_size}, {ground_half_size}]²")


def _look_at_axes(offset: Sequence[float]) -> list[float]:
    """Camera ``xyaxes`` looking from ``offset`` back at the origin, horizon level."""
    forward = -np.asarray(offset, dtype=float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return [*right.tolist(), *up.tolist()]


def _xyaxes_quat(xyaxes: Sequence[float]) -> np.ndarray:
    x = np.asarray(xyaxes[:3], dtype=float)
    y = np.asarray(xyaxes[3:], dtype=float)
    z = np.cross(x, y)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.stack([x, y, z], axis=1).ravel())
    return quat


def new_spec(config: SceneConfig, model_name: str, meshdir: str | None = None) -> mujoco.MjSpec:
    """An empty spec with the visual settings every scene shares."""
    spec = mujoco.MjSpec()
    spec.modelname = model_name
    if meshdir is not None:
        spec.meshdir = meshdir
    spec.option.timestep = config.timestep
    # Kinematic world: no contacts to compute, and mocap bodies are placed, not simulated.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    vis = spec.visual
    size = max(config.camera.resolution, config.chase_width, config.chase_height)
    vis.global_.offwidth = size
    vis.global_.offheight = size
    # No multisampling: segmentation and depth must agree pixel for pixel at object edges.
    vis.quality.offsamples = 0
    vis.quality.shadowsize = 4096 if config.shadows else 0
    spec.stat.extent = 2.0 * config.camera.altitude
    spec.stat.center = [0.0, 0.0, 0.0]
    vis.map.znear = config.znear / spec.stat.extent
    vis.map.zfar = config.zfar / spec.stat.extent
    return spec


def add_world(spec: mujoco.MjSpec, config: SceneConfig) -> None:
    """Ground plane with a checker texture and a sun light."""
    tex = spec.add_texture(
        name="ground",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=GROUND_TEXTURE_PX,
        height=GROUND_TEXTURE_PX,
        rgb1=list(GROUND_RGB[0]),
        rgb2=list(GROUND_RGB[1]),
    )
    mat = spec.add_material(name="ground", texrepeat=[1.0 / GROUND_TILE, 1.0 / GROUND_TILE], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    half = config.ground_half_size
    spec.worldbody.add_geom(
        name=A.FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[half, half, PLANE_THICKNESS],
        material="ground",
        group=A.GROUP_WORLD,
    )
    spec.worldbody.add_light(
        name=A.SUN_LIGHT,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.0, 0.0, config.light_height],
        dir=[0.3, 0.2, -1.0],
        castshadow=config.shadows,
        diffuse=[0.8, 0.8, 0.8],
    )


def plane_cell(half_size: float, spacing: float) -> float:
    """Half-side of the grid cells MuJoCo draws a plane of ``half_size`` with, metres.

    MuJoCo's renderer divides a finite plane into cells of half-side
    max(spacing, half_size / (mjMAXPLANEGRID − 2)) laid out from its centre, so a
    smaller plane at the same place with this cell size as its spacing is drawn
    with the same grid lines.
    """
    return max(spacing, half_size / (mujoco.mjMAXPLANEGRID - 2))


def add_sensor_floor(spec: mujoco.MjSpec, config: SceneConfig) -> None:
    """The sensor floor (:attr:`SceneConfig.sensor_floor_half_size`): the ground's central square, same grid.

    A plane at the ground's pose whose grid cells are the ground's own, in a
    group only the depth and segmentation pass shows; it collides with nothing.
    """
    half = config.sensor_floor_half_size
    if half <= 0 or half >= config.ground_half_size:  # nothing to save
        return
    spec.worldbody.add_geom(
        name=A.SENSOR_FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[half, half, plane_cell(config.ground_half_size, PLANE_THICKNESS)],
        group=A.GROUP_SENSOR_FLOOR,
        contype=0,
        conaffinity=0,
    )


def add_quadrotor(spec: mujoco.MjSpec, config: SceneConfig, mesh_file: str) -> mujoco.MjsBody:
    """The quadrotor: a mocap body at the flight altitude with its two cameras.

    Args:
        spec: Spec to add to.
        config: Scene settings (altitude, cameras).
        mesh_file: Quadrotor visual mesh, absolute or relative to ``spec.meshdir``.

    """
    robot = spec.add_default(A.ROBOT_CLASS, spec.default)
    visual = spec.add_default(f"{A.ROBOT_CLASS}_{A.VISUAL_CLASS}", robot)
    visual.geom.group = A.GROUP_ROBOT_VISUAL
    visual.geom.contype = 0
    visual.geom.conaffinity = 0
    visual.geom.rgba = list(QUADROTOR_RGBA)
    collision = spec.add_default(f"{A.ROBOT_CLASS}_{A.COLLISION_CLASS}", robot)
    collision.geom.group = A.GROUP_COLLISION
    spec.add_mesh(name=A.QUADROTOR_MESH, file=mesh_file)
    cam = config.camera
    body = spec.worldbody.add_body(name=A.QUADROTOR_BODY, mocap=True, pos=[0.0, 0.0, cam.altitude])
    body.add_geom(
        default=visual,
        name=f"{A.QUADROTOR_BODY}_visual",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=A.QUADROTOR_MESH,
    )
    body.add_geom(
        default=collision,
        name=f"{A.QUADROTOR_BODY}_collision",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=A.QUADROTOR_MESH,
    )
    # At the body origin (the mesh's base), so the camera height is exactly the altitude and
    # the footprint exactly the FoV square. Identity orientation: looks down world −z, image
    # right = world +x, image up = world +y.
    body.add_camera(name=A.DOWN_CAMERA, pos=[0.0, 0.0, 0.0], fovy=cam.fovy_deg)
    # Track mode: the chase view follows the quadrotor's position but keeps its world
    # orientation, so the body's tilt shows in the video instead of tilting the whole view.
    body.add_camera(
        name=A.CHASE_CAMERA,
        pos=list(config.chase_offset),
        quat=_xyaxes_quat(_look_at_axes(config.chase_offset)).tolist(),
        fovy=config.chase_fovy,
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACK,
    )
    return body


def add_landmarks(
    spec: mujoco.MjSpec,
    objects: Sequence[LandmarkObject],
    positions: np.ndarray,
    yaws: np.ndarray | None = None,
) -> None:
    """Landmark j: a mocap body at ``positions[j]`` showing ``objects[j % len(objects)]``.

    Each landmark has its own visual geom, which is its segmentation identity.

    Raises:
        ValueError: For an empty object list, duplicate object names or a bad layout.

    """
    check_layout(positions, len(objects))
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate landmark object names {sorted({n for n in names if names.count(n) > 1})}")
    positions = np.asarray(positions, dtype=float)
    yaws = np.zeros(len(positions)) if yaws is None else np.asarray(yaws, dtype=float)
    base = spec.add_default(A.LANDMARK_CLASS, spec.default)
    visual = spec.add_default(f"{A.LANDMARK_CLASS}_{A.VISUAL_CLASS}", base)
    visual.geom.group = A.GROUP_LANDMARK_VISUAL
    visual.geom.contype = 0
    visual.geom.conaffinity = 0
    collision = spec.add_default(f"{A.LANDMARK_CLASS}_{A.COLLISION_CLASS}", base)
    collision.geom.group = A.GROUP_COLLISION
    for obj in objects:
        inertia = (
            mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT if obj.watertight else mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        )
        spec.add_mesh(name=obj.name, file=obj.file, inertia=inertia)
        spec.add_material(name=obj.name, rgba=list(obj.rgba))
    for j, (xy, yaw) in enumerate(zip(positions, yaws, strict=True)):
        obj = objects[j % len(objects)]
        quat = [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
        body = spec.worldbody.add_body(name=A.landmark_body(j), mocap=True, pos=[xy[0], xy[1], 0.0], quat=quat)
        common = {"type": mujoco.mjtGeom.mjGEOM_MESH, "meshname": obj.name}
        body.add_geom(default=visual, name=A.landmark_geom(j), material=obj.name, **common)
        body.add_geom(default=collision, name=A.landmark_collision_geom(j), **common)


def build_scene(
    objects: Sequence[LandmarkObject],
    positions: np.ndarray,
    config: SceneConfig | None = None,
    yaws: np.ndarray | None = None,
    quadrotor_mesh: str | None = None,
    meshdir: str | None = None,
) -> mujoco.MjSpec:
    """The full scene (world, quadrotor, landmarks) as one spec.

    Args:
        objects: Landmark objects (landmark j shows ``objects[j % len]``).
        positions: Landmark positions (n, 2), metres.
        config: Scene settings.
        yaws: Landmark headings (n,), radians.
        quadrotor_mesh: Quadrotor mesh file (default: the committed one).
        meshdir: Mesh folder the relative file names refer to.

    """
    config = config or SceneConfig()
    check_layout(positions, len(objects), config.ground_half_size)
    spec = new_spec(config, "landmark_scene", meshdir)
    add_world(spec, config)
    add_sensor_floor(spec, config)
    add_quadrotor(spec, config, quadrotor_mesh or str(A.library_mesh_path(A.QUADROTOR_MESH)))
    add_landmarks(spec, objects, positions, yaws)
    return spec


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a spec, turning MuJoCo's compile errors into ValueErrors that name the cause."""
    try:
        return spec.compile()
    except Exception as exc:  # mujoco raises a plain Exception subclass for compile errors
        raise ValueError(f"scene does not compile: {exc}") from None


def step_warnings(model: mujoco.MjModel, steps: int = 10) -> dict[str, int]:
    """Step a fresh ``MjData`` and return the MuJoCo warnings raised (name -> count)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for _ in range(steps):
        mujoco.mj_step(model, data)
    counts = {}
    for name, warning in mujoco.mjtWarning.__members__.items():
        if warning == mujoco.mjtWarning.mjNWARNING:
            continue
        n = int(data.warning[int(warning)].number)
        if n:
            counts[name] = n
    return counts
