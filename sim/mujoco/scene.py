"""Scene authoring with ``mujoco.MjSpec``: ground, sun, quadrotor, landmarks.

One builder serves the environment (in memory, library meshes), the committed
``assets/`` files and ``scripts/author_scene.py`` (user meshes written to disk),
so every variant is generated, none hand-copied. The world is kinematic: the
quadrotor and the landmarks are mocap bodies that the environment places, and
contacts are disabled because nothing in the task touches anything.

Why one module: the ground, the robot, the landmarks and their materials are added to
one ``MjSpec`` by builders that share its names (:mod:`sim.mujoco.assets`), classes and
visual groups; distractors, terrain and mesh textures are prepared in their own modules
(:mod:`sim.mujoco.distractors`, :mod:`sim.mujoco.terrain`, :mod:`sim.mujoco.catalog`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np
import trimesh

from sim.mujoco import assets
from sim.mujoco.config import SceneConfig
from sim.mujoco.terrain import TerrainConfig, add_terrain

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
GROUNDS: tuple[str, ...] = ("checker", "flat", "noise")
"""Built-in grounds: the grass checker (default), one grass tone, grass speckled at random
(MuJoCo's random marks); ``ground=`` may also be an image file (PNG, JPEG)."""
GROUND_NOISE = 0.08
"""Share of the ``noise`` ground's texels that are speckles."""
GROUND_MARK_RGB = (0.30, 0.34, 0.24)
"""Colour of the ``noise`` ground's speckles (dry, darker grass)."""
GROUND_IMAGE_TILE = 8.0
"""Ground width one copy of a ground image covers, metres (tiled over the plane)."""
IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg")
"""Ground image formats."""


@dataclass(frozen=True)
class LandmarkObject:
    """A landmark's mesh as the scene refers to it.

    Attributes:
        name: Mesh asset name.
        file: Mesh file, absolute or relative to the scene's mesh folder.
        rgba: Colour.
        watertight: Closed mesh (solid inertia) or not (shell inertia).
        calibration: The library object whose per-object calibration terms apply
            (the same shape); None for an object with no calibration of its own,
            which takes the preset's defaults (:mod:`sim.mujoco.catalog`).
        mesh: The normalized mesh, given to MuJoCo in memory instead of ``file``
            (a user mesh that normalizing changed, or a format MuJoCo cannot read).
        texture: The mesh's texture image (H, W, 3) uint8, row 0 at the top (with
            ``mesh``; ``rgba`` is then white so the image shows as it is).
        texcoords: Its texture coordinate per vertex of ``mesh`` (n, 2), MuJoCo's
            convention (v = 0 at the image's top row).
        texture_file: The texture image file of a ``file`` mesh with texture
            coordinates of its own (an authored scene's OBJ), relative to the model's folder.

    """

    name: str
    file: str
    rgba: tuple[float, float, float, float]
    watertight: bool = True
    calibration: str | None = None
    mesh: trimesh.Trimesh | None = field(default=None, compare=False, repr=False)
    texture: np.ndarray | None = field(default=None, compare=False, repr=False)
    texcoords: np.ndarray | None = field(default=None, compare=False, repr=False)
    texture_file: str | None = None


def library_objects(names: Sequence[str] = assets.LANDMARK_LIBRARY) -> list[LandmarkObject]:
    """The committed library objects, with absolute mesh paths.

    Raises:
        ValueError: For no names, a name outside :data:`~sim.mujoco.assets.LANDMARK_LIBRARY`
            (the quadrotor is no landmark) or a missing mesh file (run ``scripts/make_assets.py``).

    """
    if isinstance(names, str):
        raise ValueError(f"objects must be a list of library object names, got the string {names!r}")
    names = list(names)
    if not names:
        raise ValueError(f"give at least one landmark object; choose from {list(assets.LANDMARK_LIBRARY)}")
    unknown = [n for n in names if n not in assets.LANDMARK_LIBRARY]
    if unknown:
        raise ValueError(f"unknown library object(s) {unknown}; choose landmarks from {list(assets.LANDMARK_LIBRARY)}")
    objects = []
    for name in names:
        path = assets.library_mesh_path(name)
        if not path.is_file():
            raise ValueError(f"library mesh {path} is missing; run `python scripts/make_assets.py`")
        objects.append(LandmarkObject(name, str(path), assets.LANDMARK_RGBA[name], calibration=name))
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


def check_ground(ground: str) -> str:
    """A ``ground=`` value: one of :data:`GROUNDS` or an existing image file.

    Raises:
        ValueError: For an unknown name, a missing image or another file type.

    """
    if not isinstance(ground, str) or not ground:
        raise ValueError(f"ground must be one of {list(GROUNDS)} or an image file, got {ground!r}")
    if ground in GROUNDS:
        return ground
    path = Path(ground)
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise ValueError(f"unknown ground {ground!r}: choose from {list(GROUNDS)} or give an image ({IMAGE_SUFFIXES})")
    if not path.is_file():
        raise ValueError(f"ground image {path} does not exist")
    return ground


def read_image(path: str | Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB, row 0 at the top.

    Raises:
        ValueError: For a file OpenCV cannot read as an image.

    """
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"image file {path} is not a readable PNG or JPEG")
    return np.ascontiguousarray(bgr[..., ::-1])


def add_world(
    spec: mujoco.MjSpec,
    config: SceneConfig,
    ground: str = "checker",
    image_file: str | None = None,
    terrain: TerrainConfig | None = None,
) -> None:
    """Ground plane with a texture (:data:`GROUNDS` or an image, :func:`check_ground`) and a sun light.

    Args:
        spec: Spec to add to.
        config: Scene settings (ground size, light).
        ground: The ground's texture.
        image_file: For an image ground, the file name the MJCF refers to (relative to the
            model's folder, for a scene written to disk); None: the image goes in memory.
        terrain: A :class:`~sim.mujoco.terrain.TerrainConfig`: the ground is its height
            field instead of the plane (None or a flat one: the plane).

    """
    ground = check_ground(ground)
    tile = GROUND_TILE
    common = {"name": "ground", "type": mujoco.mjtTexture.mjTEXTURE_2D}
    if ground in GROUNDS:
        tex = spec.add_texture(
            **common,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT if ground != "checker" else mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            width=GROUND_TEXTURE_PX,
            height=GROUND_TEXTURE_PX,
            rgb1=list(GROUND_RGB[0]),
            rgb2=list(GROUND_RGB[1]),
        )
        if ground == "noise":
            tex.mark = mujoco.mjtMark.mjMARK_RANDOM
            tex.random = GROUND_NOISE
            tex.markrgb = list(GROUND_MARK_RGB)
    else:
        if image_file is not None:
            tex = spec.add_texture(**common, file=image_file)
        else:
            image = read_image(ground)
            tex = spec.add_texture(**common, width=image.shape[1], height=image.shape[0], nchannel=3)
            tex.data = image.tobytes()
        tile = GROUND_IMAGE_TILE
    mat = spec.add_material(name="ground", texrepeat=[1.0 / tile, 1.0 / tile], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    half = config.ground_half_size
    if terrain is not None and not terrain.flat:
        add_terrain(spec, terrain, half, "ground")
    else:
        spec.worldbody.add_geom(
            name=assets.FLOOR_GEOM,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[half, half, PLANE_THICKNESS],
            material="ground",
            group=assets.GROUP_WORLD,
        )
    spec.worldbody.add_light(
        name=assets.SUN_LIGHT,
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
        name=assets.SENSOR_FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[half, half, plane_cell(config.ground_half_size, PLANE_THICKNESS)],
        group=assets.GROUP_SENSOR_FLOOR,
        contype=0,
        conaffinity=0,
    )


def add_view_floor(spec: mujoco.MjSpec, config: SceneConfig) -> bool:
    """The view floor: the sensor floor's square and grid with the ground's material, for RGB images.

    Drawn in place of the ground (group :data:`~sim.mujoco.assets.GROUP_VIEW_FLOOR`)
    where the view lies inside it, it gives the ground's look at the cost of its
    central cells only (the full ground is tens of thousands of grid quads, most of a
    software rasterizer's time at small images); the same texture and cell size, so
    the images match the ground's to rounding of its vertices (at most 1 DN, at a few
    pixels of a frame). For a flat ground only; returns whether it was added.
    """
    half = config.sensor_floor_half_size
    if half <= 0 or half >= config.ground_half_size:
        return False
    spec.worldbody.add_geom(
        name=assets.VIEW_FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[half, half, plane_cell(config.ground_half_size, PLANE_THICKNESS)],
        material="ground",
        group=assets.GROUP_VIEW_FLOOR,
        contype=0,
        conaffinity=0,
    )
    return True


def add_quadrotor(spec: mujoco.MjSpec, config: SceneConfig, mesh_file: str) -> mujoco.MjsBody:
    """The quadrotor: a mocap body at the flight altitude with its two cameras.

    Args:
        spec: Spec to add to.
        config: Scene settings (altitude, cameras).
        mesh_file: Quadrotor visual mesh, absolute or relative to ``spec.meshdir``.

    """
    robot = spec.add_default(assets.ROBOT_CLASS, spec.default)
    visual = spec.add_default(f"{assets.ROBOT_CLASS}_{assets.VISUAL_CLASS}", robot)
    visual.geom.group = assets.GROUP_ROBOT_VISUAL
    visual.geom.contype = 0
    visual.geom.conaffinity = 0
    visual.geom.rgba = list(QUADROTOR_RGBA)
    collision = spec.add_default(f"{assets.ROBOT_CLASS}_{assets.COLLISION_CLASS}", robot)
    collision.geom.group = assets.GROUP_COLLISION
    spec.add_mesh(name=assets.QUADROTOR_MESH, file=mesh_file)
    cam = config.camera
    body = spec.worldbody.add_body(name=assets.QUADROTOR_BODY, mocap=True, pos=[0.0, 0.0, cam.altitude])
    body.add_geom(
        default=visual,
        name=f"{assets.QUADROTOR_BODY}_visual",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=assets.QUADROTOR_MESH,
    )
    body.add_geom(
        default=collision,
        name=f"{assets.QUADROTOR_BODY}_collision",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=assets.QUADROTOR_MESH,
    )
    # At the body origin (the mesh's base), so the camera height is exactly the altitude and
    # the footprint exactly the FoV square. Identity orientation: looks down world −z, image
    # right = world +x, image up = world +y.
    body.add_camera(name=assets.DOWN_CAMERA, pos=[0.0, 0.0, 0.0], fovy=cam.fovy_deg)
    # Track mode: the chase view follows the quadrotor's position but keeps its world
    # orientation, so the body's tilt shows in the video instead of tilting the whole view.
    body.add_camera(
        name=assets.CHASE_CAMERA,
        pos=list(config.chase_offset),
        quat=_xyaxes_quat(_look_at_axes(config.chase_offset)).tolist(),
        fovy=config.chase_fovy,
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACK,
    )
    return body


def add_object_assets(spec: mujoco.MjSpec, obj: LandmarkObject) -> None:
    """The mesh (its file, or in memory with its texture coordinates), texture and material of ``obj``."""
    inertia = (
        mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT if obj.watertight else mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    )
    textured = obj.mesh is not None and obj.texture is not None and obj.texcoords is not None
    if obj.mesh is None:
        spec.add_mesh(name=obj.name, file=obj.file, inertia=inertia)
    else:
        mesh = spec.add_mesh(name=obj.name, inertia=inertia)
        mesh.uservert = np.asarray(obj.mesh.vertices, dtype=float).ravel().tolist()
        faces = np.asarray(obj.mesh.faces, dtype=int).ravel().tolist()
        mesh.userface = faces
        if textured:
            mesh.usertexcoord = np.asarray(obj.texcoords, dtype=float).ravel().tolist()
            mesh.userfacetexcoord = faces
    material = spec.add_material(name=obj.name, rgba=list(obj.rgba))
    if obj.mesh is None and obj.texture_file is not None:
        tex = spec.add_texture(
            name=assets.object_texture(obj.name), type=mujoco.mjtTexture.mjTEXTURE_2D, file=obj.texture_file
        )
        material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    if textured:
        image = np.ascontiguousarray(obj.texture, dtype=np.uint8)
        tex = spec.add_texture(
            name=assets.object_texture(obj.name),
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            width=image.shape[1],
            height=image.shape[0],
            nchannel=3,
        )
        tex.data = image.tobytes()
        material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name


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
    base = spec.add_default(assets.LANDMARK_CLASS, spec.default)
    visual = spec.add_default(f"{assets.LANDMARK_CLASS}_{assets.VISUAL_CLASS}", base)
    visual.geom.group = assets.GROUP_LANDMARK_VISUAL
    visual.geom.contype = 0
    visual.geom.conaffinity = 0
    collision = spec.add_default(f"{assets.LANDMARK_CLASS}_{assets.COLLISION_CLASS}", base)
    collision.geom.group = assets.GROUP_COLLISION
    for obj in objects:
        add_object_assets(spec, obj)
    for j, (xy, yaw) in enumerate(zip(positions, yaws, strict=True)):
        obj = objects[j % len(objects)]
        quat = [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
        body = spec.worldbody.add_body(name=assets.landmark_body(j), mocap=True, pos=[xy[0], xy[1], 0.0], quat=quat)
        common = {"type": mujoco.mjtGeom.mjGEOM_MESH, "meshname": obj.name}
        body.add_geom(default=visual, name=assets.landmark_geom(j), material=obj.name, **common)
        body.add_geom(default=collision, name=assets.landmark_collision_geom(j), **common)


def add_distractors(
    spec: mujoco.MjSpec,
    objects: Sequence[LandmarkObject],
    positions: np.ndarray,
    yaws: np.ndarray | None = None,
    known: Sequence[LandmarkObject] = (),
) -> None:
    """Distractor k: a mocap body at ``positions[k]`` showing ``objects[k % len(objects)]``.

    A distractor is rendered like a landmark (the downward camera sees it and it fills
    the depth image) but its geom carries no landmark label. Objects of ``known`` (the
    landmarks') already have their mesh and material in ``spec`` and share them.

    Raises:
        ValueError: For no objects, or a distractor object with a landmark object's
            name but another mesh or colour.

    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    if len(positions) == 0:
        return
    if not objects:
        raise ValueError("distractors need at least one object")
    yaws = np.zeros(len(positions)) if yaws is None else np.asarray(yaws, dtype=float)
    by_name = {o.name: o for o in known}
    visual = spec.add_default(assets.DISTRACTOR_CLASS, spec.default)
    visual.geom.group = assets.GROUP_LANDMARK_VISUAL
    visual.geom.contype = 0
    visual.geom.conaffinity = 0
    for obj in dict.fromkeys(objects):
        if obj.name in by_name:
            if by_name[obj.name] != obj:
                raise ValueError(f"distractor object {obj.name!r} has a landmark object's name but another mesh")
            continue
        by_name[obj.name] = obj
        add_object_assets(spec, obj)
    for k, (xy, yaw) in enumerate(zip(positions, yaws, strict=True)):
        obj = objects[k % len(objects)]
        quat = [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
        body = spec.worldbody.add_body(name=assets.distractor_body(k), mocap=True, pos=[xy[0], xy[1], 0.0], quat=quat)
        body.add_geom(
            default=visual,
            name=assets.distractor_geom(k),
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=obj.name,
            material=obj.name,
        )


def build_scene(
    objects: Sequence[LandmarkObject],
    positions: np.ndarray,
    config: SceneConfig | None = None,
    yaws: np.ndarray | None = None,
    quadrotor_mesh: str | None = None,
    meshdir: str | None = None,
    ground: str = "checker",
    terrain: TerrainConfig | None = None,
    distractor_objects: Sequence[LandmarkObject] = (),
    distractor_positions: np.ndarray | None = None,
    distractor_yaws: np.ndarray | None = None,
) -> mujoco.MjSpec:
    """The full scene (world, quadrotor, landmarks, distractors) as one spec.

    Args:
        objects: Landmark objects (landmark j shows ``objects[j % len]``).
        positions: Landmark positions (n, 2), metres.
        config: Scene settings.
        yaws: Landmark headings (n,), radians.
        quadrotor_mesh: Quadrotor mesh file (default: the committed one).
        meshdir: Mesh folder the relative file names refer to.
        ground: The ground's texture (:func:`check_ground`).
        terrain: A :class:`~sim.mujoco.terrain.TerrainConfig` (None: the flat plane).
        distractor_objects: Objects of the distractors (distractor k shows ``[k % len]``).
        distractor_positions: Distractor positions (k, 2), metres (None: no distractors).
        distractor_yaws: Distractor headings (k,), radians.

    """
    config = config or SceneConfig()
    check_layout(positions, len(objects), config.ground_half_size)
    spec = new_spec(config, "landmark_scene", meshdir)
    add_world(spec, config, ground, terrain=terrain)
    if terrain is None or terrain.flat:  # the sensor floor is the flat plane's own grid
        add_sensor_floor(spec, config)
    add_quadrotor(spec, config, quadrotor_mesh or str(assets.library_mesh_path(assets.QUADROTOR_MESH)))
    add_landmarks(spec, objects, positions, yaws)
    if distractor_positions is not None and len(distractor_positions):
        check_layout(distractor_positions, None, config.ground_half_size)
        add_distractors(spec, distractor_objects, distractor_positions, distractor_yaws, known=objects)
    return spec


def geom_vertices_in_body(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """A mesh geom's vertices (k, 3) in its body's frame, metres."""
    mesh = int(model.geom_dataid[geom])
    start, count = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
    verts = np.asarray(model.mesh_vert[start : start + count], dtype=float)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[geom])
    return verts @ rot.reshape(3, 3).T + model.geom_pos[geom]


def planar_radius(model: mujoco.MjModel, geom: int) -> float:
    """Largest planar distance of a mesh geom's vertices from its body origin, metres."""
    return float(np.linalg.norm(geom_vertices_in_body(model, geom)[:, :2], axis=1).max())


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
