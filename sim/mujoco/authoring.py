"""Writing scenes to disk, Menagerie style: ``scene.xml`` includes ``quadrotor.xml``.

The files load with plain ``mujoco.MjModel.from_xml_path`` and in MuJoCo's
viewer; meshes sit in ``meshes/`` beside the XML. Beside them, ``world.json``
(:data:`~sim.mujoco.assets.SCENE_MANIFEST`) describes the scene for the
evaluations (``--scene DIR``, :func:`read_scene`)::

    {"format": "author_scene", "version": 1,
     "objects": ["meshes/a.stl", ...],          the landmark catalog, in order (landmark j: [j % K])
     "landmarks": [[x, y], ...], "yaws": [rad, ...],
     "distractor_objects": ["meshes/b.stl"],    the distractors' catalog (distractor k: [k % K'])
     "distractors": [[x, y], ...], "distractor_yaws": [rad, ...],
     "ground": "checker"}                       or "flat", "noise", or an image file in the folder

Paths are relative to the scene folder, positions in metres.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import mujoco
import numpy as np
from trimesh.exchange.obj import export_obj

from sim.io import atomic_write, atomic_write_json, atomic_write_text, read_json_file
from sim.mujoco import assets
from sim.mujoco.catalog import appearance, mesh_texture
from sim.mujoco.config import SceneConfig
from sim.mujoco.meshes import MeshInfo
from sim.mujoco.scene import GROUNDS as BUILTIN_GROUNDS
from sim.mujoco.scene import (
    LandmarkObject,
    add_distractors,
    add_landmarks,
    add_quadrotor,
    add_world,
    check_ground,
    check_layout,
    new_spec,
)
from sim.mujoco.terrain import TerrainConfig, terrain_heights, terrain_record

GROUND_IMAGE = "ground"
"""Stem of an image ground's copy in a scene folder (its suffix kept)."""
TERRAIN_IMAGE = "terrain"
"""Stem of a height image's copy in a scene folder (its suffix kept)."""

MANIFEST_FORMAT = "author_scene"
"""``format`` of a scene manifest."""
MANIFEST_VERSION = 1
"""``version`` of the scene manifest this code writes and reads."""

MIN_CLEARANCE = 0.05
"""Smallest gap between the footprint circles of two landmarks in an authored layout, metres."""


def check_authored_layout(positions: np.ndarray, footprints: Sequence[float], ground_half_size: float) -> None:
    """An authored layout must also keep landmarks apart.

    Args:
        positions: Landmark positions (n, 2), metres.
        footprints: Footprint of each landmark's object (n,), metres.
        ground_half_size: Half-side of the ground, metres.

    Raises:
        ValueError: For a bad shape, non-finite or off-ground positions, or two
            landmarks whose footprints overlap.

    """
    check_layout(positions, None, ground_half_size)
    positions = np.asarray(positions, dtype=float)
    radius = 0.5 * np.asarray(footprints, dtype=float)
    for i in range(len(positions)):
        for j in range(i + 1, len(positions)):
            gap = np.linalg.norm(positions[i] - positions[j]) - radius[i] - radius[j]
            if gap < MIN_CLEARANCE:
                raise ValueError(
                    f"landmarks {i} and {j} at {positions[i].tolist()} and {positions[j].tolist()} overlap "
                    f"(gap {gap:.3f} m < {MIN_CLEARANCE} m); move them apart"
                )


def random_layout(
    rng: np.random.Generator, n: int, bound: float, footprints: Sequence[float], max_tries: int = 10000
) -> np.ndarray:
    """Draw n positions uniform in [−bound, bound]² whose footprints do not overlap.

    Raises:
        ValueError: If no such layout is found in ``max_tries`` draws (area too small).

    """
    radius = 0.5 * np.asarray(footprints, dtype=float)
    placed: list[np.ndarray] = []
    for _ in range(max_tries):
        if len(placed) == n:
            break
        p = rng.uniform(-bound, bound, 2)
        j = len(placed)
        if all(np.linalg.norm(p - q) - radius[j] - radius[k] >= MIN_CLEARANCE for k, q in enumerate(placed)):
            placed.append(p)
    if len(placed) < n:
        raise ValueError(f"cannot place {n} landmarks without overlap in [-{bound}, {bound}]²; increase --bound")
    return np.array(placed)


def place_distractors(
    rng: np.random.Generator,
    k: int,
    bound: float,
    landmarks: np.ndarray,
    landmark_radii: Sequence[float],
    radii: Sequence[float],
    max_tries: int = 10000,
) -> np.ndarray:
    """Draw k distractor positions uniform in [−bound, bound]², clear of the landmarks and of each other.

    Args:
        rng: The generator to draw from.
        k: Number of distractors.
        bound: Half-width of the area, metres.
        landmarks: Landmark positions (n, 2), metres.
        landmark_radii: Planar radius of each landmark's object (n,), metres.
        radii: Planar radius of each distractor's object (k,), metres.
        max_tries: Draws before giving up.

    Raises:
        ValueError: If the area cannot hold them ``MIN_CLEARANCE`` apart in ``max_tries`` draws.

    """
    others = [np.asarray(p, dtype=float) for p in np.asarray(landmarks, dtype=float).reshape(-1, 2)]
    other_r = [float(r) for r in landmark_radii]
    placed: list[np.ndarray] = []
    for _ in range(max_tries):
        if len(placed) == k:
            break
        p = rng.uniform(-bound, bound, 2)
        r = float(radii[len(placed)])
        if all(np.linalg.norm(p - q) - r - s >= MIN_CLEARANCE for q, s in zip(others, other_r, strict=True)):
            placed.append(p)
            others.append(p)
            other_r.append(r)
    if len(placed) < k:
        raise ValueError(
            f"cannot place {k} distractors clear of {len(landmarks)} landmarks in [-{bound}, {bound}]²: use fewer"
        )
    return np.array(placed).reshape(-1, 2)


def _with_include(xml: str, include: str) -> str:
    head, sep, rest = xml.partition(">")
    if not head.lstrip().startswith("<mujoco"):
        # to_xml may emit an XML comment first; the include goes after the root tag.
        start = xml.index("<mujoco")
        end = xml.index(">", start) + 1
        return xml[:end] + f'\n  <include file="{include}"/>' + xml[end:]
    return head + sep + f'\n  <include file="{include}"/>' + rest


def default_rgba(
    meshes: Sequence[MeshInfo], palette: Sequence[tuple[float, float, float, float]] = assets.USER_RGBA
) -> list[tuple[float, float, float, float]]:
    """The colours the environments give these meshes (:func:`sim.mujoco.catalog.appearance`)."""
    return [appearance(info.mesh, i, palette)[0] for i, info in enumerate(meshes)]


def write_object_files(mesh_dir: Path, info: MeshInfo, colour: tuple[float, float, float, float]) -> LandmarkObject:
    """Write one object's mesh into ``mesh_dir``: binary STL, or OBJ + MTL + PNG where it has a texture.

    Returns:
        The object as the written ``scene.xml`` refers to it (file names relative to the mesh folder).

    """
    texture = mesh_texture(info.mesh)
    if texture is None:
        file = f"{info.name}{assets.MESH_EXT}"
        atomic_write(mesh_dir / file, lambda tmp: info.mesh.export(str(tmp), file_type="stl"))
        return LandmarkObject(info.name, file, colour, info.watertight)
    image = f"{info.name}.png"
    mtl = f"{info.name}.mtl"
    text, files = export_obj(info.mesh, include_texture=True, return_texture=True, mtl_name=mtl)
    # One image per object under its own name (trimesh names every image material_0.png).
    lines = [f"map_Kd {image}" if ln.startswith("map_Kd") else ln for ln in files[mtl].decode().splitlines()]
    rgb = np.ascontiguousarray(texture[0][..., ::-1])
    atomic_write(mesh_dir / image, lambda tmp: cv2.imwrite(str(tmp), rgb), suffix=".png")
    atomic_write_text(mesh_dir / mtl, "\n".join(lines) + "\n")
    atomic_write_text(mesh_dir / f"{info.name}.obj", text)
    return LandmarkObject(
        info.name, f"{info.name}.obj", colour, info.watertight, texture_file=f"{assets.MESH_SUBDIR}/{image}"
    )


def write_scene_files(
    out_dir: str | Path,
    meshes: Sequence[MeshInfo],
    positions: np.ndarray,
    yaws: np.ndarray | None = None,
    config: SceneConfig | None = None,
    quadrotor_mesh: str | Path | None = None,
    rgba: Sequence[tuple[float, float, float, float]] | None = None,
    distractor_meshes: Sequence[MeshInfo] = (),
    distractor_positions: np.ndarray | None = None,
    distractor_yaws: np.ndarray | None = None,
    ground: str = "checker",
    terrain: TerrainConfig | None = None,
) -> Path:
    """Write ``scene.xml``, ``quadrotor.xml``, ``world.json`` and ``meshes/`` to ``out_dir``.

    Everything is validated before anything is written, so a bad layout leaves no
    folder behind; callers that want a whole-folder replacement write into
    :func:`sim.io.staged_dir`.

    Args:
        out_dir: Output folder (created).
        meshes: Normalized landmark meshes; landmark j shows ``meshes[j % len]``.
        positions: Landmark positions (n, 2), metres.
        yaws: Landmark headings (n,), radians.
        config: Scene settings.
        quadrotor_mesh: Quadrotor mesh file to copy (default: the committed one).
        rgba: Colour per mesh (default: :func:`default_rgba`, the environments' colours).
        distractor_meshes: Meshes of the distractors (distractor k shows ``[k % len]``).
        distractor_positions: Distractor positions (k, 2), metres (None: none).
        distractor_yaws: Distractor headings (k,), radians.
        ground: The ground's texture (:func:`sim.mujoco.scene.check_ground`); an image
            is copied into the folder.
        terrain: A height-field ground (the objects stand on it; a height image is
            copied into the folder); None: the plane.

    Returns:
        Path of ``scene.xml``.

    Raises:
        ValueError: For a bad layout, overlapping objects, a distractor mesh with a
            landmark mesh's name but another shape, or if the written scene fails to compile.

    """
    config = config or SceneConfig()
    out = Path(out_dir)
    mesh_dir = out / assets.MESH_SUBDIR
    if not meshes:
        raise ValueError("a scene needs at least one landmark mesh")
    ground = check_ground(ground)
    check_layout(positions, len(meshes), config.ground_half_size)
    footprints = [meshes[j % len(meshes)].footprint for j in range(len(positions))]
    check_authored_layout(positions, footprints, config.ground_half_size)
    distractors = np.zeros((0, 2)) if distractor_positions is None else np.asarray(distractor_positions, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if len(distractors):
        if not distractor_meshes:
            raise ValueError("distractors need at least one mesh")
        check_layout(distractors, None, config.ground_half_size)
        every = np.concatenate([positions, distractors.reshape(-1, 2)])
        sizes = footprints + [distractor_meshes[k % len(distractor_meshes)].footprint for k in range(len(distractors))]
        check_authored_layout(every, sizes, config.ground_half_size)
    names = {m.name: m for m in meshes}
    for info in distractor_meshes:
        if info.name in names and not np.array_equal(names[info.name].mesh.vertices, info.mesh.vertices):
            raise ValueError(f"distractor mesh {info.name!r} has a landmark mesh's name but another shape: rename it")
    colours = list(rgba) if rgba is not None else default_rgba(meshes)
    if len(colours) != len(meshes):
        raise ValueError(f"got {len(colours)} colours for {len(meshes)} meshes")
    quad_src = Path(quadrotor_mesh) if quadrotor_mesh else assets.library_mesh_path(assets.QUADROTOR_MESH)
    if not quad_src.is_file():
        raise ValueError(f"quadrotor mesh {quad_src} does not exist")
    mesh_dir.mkdir(parents=True, exist_ok=True)
    objects = []
    for info, colour in zip(meshes, colours, strict=True):
        objects.append(write_object_files(mesh_dir, info, colour))
    by_name = {o.name: o for o in objects}
    distractor_objects = []
    for info, colour in zip(distractor_meshes, default_rgba(distractor_meshes, assets.DISTRACTOR_RGBA), strict=True):
        if info.name not in by_name:
            by_name[info.name] = write_object_files(mesh_dir, info, colour)
        distractor_objects.append(by_name[info.name])
    quad_file = f"{assets.QUADROTOR_MESH}{assets.MESH_EXT}"
    if quad_src.resolve() != (mesh_dir / quad_file).resolve():
        atomic_write(mesh_dir / quad_file, lambda tmp: shutil.copyfile(quad_src, tmp))

    robot = new_spec(config, assets.ROBOT_CLASS, assets.MESH_SUBDIR)
    # to_xml compiles the spec, which resolves meshdir against the model file's folder.
    robot.modelfiledir = str(out)
    add_quadrotor(robot, config, quad_file)
    atomic_write_text(out / assets.ROBOT_FILE, robot.to_xml())

    world = new_spec(config, "landmark_scene", assets.MESH_SUBDIR)
    world.modelfiledir = str(out)
    ground_entry = ground
    if ground not in BUILTIN_GROUNDS:
        ground_entry = f"{GROUND_IMAGE}{Path(ground).suffix.lower()}"
        if Path(ground).resolve() != (out / ground_entry).resolve():
            atomic_write(out / ground_entry, lambda tmp: shutil.copyfile(ground, tmp))
    terrain = terrain if terrain is not None and not terrain.flat else None
    if terrain is not None and terrain.image is not None:
        image = f"{TERRAIN_IMAGE}{Path(terrain.image).suffix.lower()}"
        if Path(terrain.image).resolve() != (out / image).resolve():
            atomic_write(out / image, lambda tmp: shutil.copyfile(terrain.image, tmp))
        terrain = replace(terrain, image=str(out / image))
    image_file = None if ground in BUILTIN_GROUNDS else ground_entry
    add_world(world, config, ground, image_file=image_file, terrain=terrain)
    add_landmarks(world, objects, positions, yaws)
    d_yaws = np.zeros(len(distractors)) if distractor_yaws is None else np.asarray(distractor_yaws, dtype=float)
    add_distractors(world, distractor_objects, distractors, d_yaws, known=objects)
    if terrain is not None:  # every object stands on the rendered surface
        flat = np.concatenate([positions, distractors.reshape(-1, 2)])
        z = terrain_heights(terrain, config.ground_half_size, flat)
        names = [assets.landmark_body(j) for j in range(len(positions))]
        names += [assets.distractor_body(k) for k in range(len(distractors))]
        for name, xy, height in zip(names, flat, z, strict=True):
            world.body(name).pos = [xy[0], xy[1], height]
    yaws = np.zeros(len(positions)) if yaws is None else np.asarray(yaws, dtype=float)
    manifest = {
        "format": MANIFEST_FORMAT,
        "version": MANIFEST_VERSION,
        "objects": [f"{assets.MESH_SUBDIR}/{o.file}" for o in objects],
        "landmarks": positions.tolist(),
        "yaws": yaws.tolist(),
        "distractor_objects": [f"{assets.MESH_SUBDIR}/{o.file}" for o in distractor_objects],
        "distractors": distractors.reshape(-1, 2).tolist(),
        "distractor_yaws": d_yaws.tolist(),
        "ground": ground_entry,
    }
    if terrain is not None:
        manifest["terrain"] = terrain_record(terrain)
    atomic_write_json(out / assets.SCENE_MANIFEST, manifest)
    scene_path = out / assets.SCENE_FILE
    atomic_write_text(scene_path, _with_include(world.to_xml(), assets.ROBOT_FILE))
    try:
        mujoco.MjModel.from_xml_path(str(scene_path))
    except Exception as exc:  # mujoco's compile errors are plain exceptions
        raise ValueError(f"written scene {scene_path} does not compile: {exc}") from None
    return scene_path


@dataclass(frozen=True)
class AuthoredScene:
    """A scene folder written by ``scripts/author_scene.py``, as its ``world.json`` describes it.

    Attributes:
        root: The scene folder.
        objects: The landmark catalog, absolute mesh paths in order.
        landmarks: Landmark positions ``((x, y), ...)``, metres.
        yaws: Landmark headings, radians.
        distractor_objects: The distractors' catalog, absolute mesh paths.
        distractors: Distractor positions, metres.
        distractor_yaws: Distractor headings, radians.
        ground: The ground: a built-in name or the absolute path of its image.
        terrain: Its height field (None: the plane).

    """

    root: Path
    objects: tuple[str, ...]
    landmarks: tuple[tuple[float, float], ...]
    yaws: tuple[float, ...]
    distractor_objects: tuple[str, ...] = ()
    distractors: tuple[tuple[float, float], ...] = ()
    distractor_yaws: tuple[float, ...] = ()
    ground: str = "checker"
    terrain: TerrainConfig | None = None

    @property
    def n_landmarks(self) -> int:
        """Number of landmarks."""
        return len(self.landmarks)


def read_scene(folder: str | Path) -> AuthoredScene:
    """Read the scene folder ``folder`` that ``scripts/author_scene.py`` wrote.

    Raises:
        ValueError: For a missing folder, a folder another tool wrote (no
            ``world.json``), a manifest of another format or version or with bad
            fields, or a mesh it names that is missing.

    """
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"scene folder {root} does not exist (give the folder scripts/author_scene.py wrote)")
    manifest = root / assets.SCENE_MANIFEST
    if not manifest.is_file():
        if (root / assets.SCENE_FILE).is_file():
            raise ValueError(
                f"{root} was not written by scripts/author_scene.py "
                f"(no {assets.SCENE_MANIFEST} beside {assets.SCENE_FILE}): "
                f"author it with `python scripts/author_scene.py --meshes ... --out DIR`, or give its meshes "
                f"with --objects {root / assets.MESH_SUBDIR}"
            )
        raise ValueError(
            f"{root} is not a scene folder: it has no {assets.SCENE_MANIFEST} (scripts/author_scene.py writes one)"
        )
    data = read_json_file(manifest, "scene manifest")

    def bad(what: str) -> ValueError:
        return ValueError(f"scene manifest {manifest}: {what}; re-author the scene with scripts/author_scene.py")

    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise bad(f"'format' must be {MANIFEST_FORMAT!r}")
    if data.get("version") != MANIFEST_VERSION:
        raise bad(f"version {data.get('version')!r} is not {MANIFEST_VERSION}, the version this code reads")

    def files(key: str, required: bool) -> tuple[str, ...]:
        names = data.get(key, [] if not required else None)
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names) or (required and not names):
            raise bad(f"'{key}' must be a {'non-empty ' if required else ''}list of mesh paths")
        out = []
        for name in names:
            path = (root / name).resolve()
            if root.resolve() not in path.parents:
                raise bad(f"mesh {name!r} lies outside the scene folder")
            if not path.is_file():
                raise ValueError(f"scene {root}: mesh {name} is missing")
            out.append(str(path))
        return tuple(out)

    def points(key: str, required: bool) -> tuple[tuple[float, float], ...]:
        value = data.get(key, [])
        arr = np.asarray(value, dtype=float) if isinstance(value, list) else np.zeros(0)
        if isinstance(value, list) and not value and not required:
            return ()
        if arr.ndim != 2 or arr.shape[1] != 2 or not len(arr) or not np.all(np.isfinite(arr)):
            raise bad(f"'{key}' must be a list of finite [x, y] pairs")
        return tuple((float(x), float(y)) for x, y in arr)

    def angles(key: str, n: int) -> tuple[float, ...]:
        value = data.get(key, [0.0] * n)
        arr = np.asarray(value, dtype=float) if isinstance(value, list) else np.zeros(0)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise bad(f"'{key}' must hold {n} finite headings (radians)")
        return tuple(float(a) for a in arr)

    try:
        landmarks = points("landmarks", True)
        distractors = points("distractors", False)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith("scene manifest"):
            raise
        raise bad("positions must be numbers") from None
    ground = data.get("ground", "checker")
    if not isinstance(ground, str) or not ground:
        raise bad("'ground' must be a ground name or an image file in the folder")
    if ground not in BUILTIN_GROUNDS:
        image = (root / ground).resolve()
        if root.resolve() not in image.parents:
            raise bad(f"ground image {ground!r} lies outside the scene folder")
        if not image.is_file():
            raise ValueError(f"scene {root}: ground image {ground} is missing")
        ground = str(image)
    try:
        check_ground(ground)
    except ValueError as exc:
        raise bad(str(exc)) from None
    terrain = None
    if data.get("terrain") is not None:
        t = data["terrain"]
        if not isinstance(t, dict):
            raise bad("'terrain' must be an object (amplitude, wavelength, seed, spacing, image)")
        image = t.get("image")
        if image is not None:
            path = (root / str(image)).resolve()
            if root.resolve() not in path.parents or not path.is_file():
                raise ValueError(f"scene {root}: terrain image {image} is missing")
            image = str(path)
        try:
            terrain = TerrainConfig(float(t["amplitude"]), float(t["wavelength"]), int(t["seed"]), image,
                                    float(t["spacing"]))  # fmt: skip
        except (KeyError, TypeError, ValueError) as exc:
            raise bad(f"bad 'terrain' ({exc})") from None
    distractor_objects = files("distractor_objects", False)
    if distractors and not distractor_objects:
        raise bad("'distractors' need 'distractor_objects'")
    return AuthoredScene(
        root=root,
        objects=files("objects", True),
        landmarks=landmarks,
        yaws=angles("yaws", len(landmarks)),
        distractor_objects=distractor_objects,
        distractors=distractors,
        distractor_yaws=angles("distractor_yaws", len(distractors)),
        ground=ground,
        terrain=terrain,
    )
