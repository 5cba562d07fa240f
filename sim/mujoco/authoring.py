"""Writing scenes to disk, Menagerie style: ``scene.xml`` includes ``quadrotor.xml``.

The files load with plain ``mujoco.MjModel.from_xml_path`` and in MuJoCo's
viewer; meshes sit in ``meshes/`` beside the XML.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from sim.io import atomic_write, atomic_write_text
from sim.mujoco import assets as A
from sim.mujoco.config import SceneConfig
from sim.mujoco.meshes import MeshInfo
from sim.mujoco.scene import LandmarkObject, add_landmarks, add_quadrotor, add_world, check_layout, new_spec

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


def write_scene_files(
    out_dir: str | Path,
    meshes: Sequence[MeshInfo],
    positions: np.ndarray,
    yaws: np.ndarray | None = None,
    config: SceneConfig | None = None,
    quadrotor_mesh: str | Path | None = None,
    rgba: Sequence[tuple[float, float, float, float]] | None = None,
) -> Path:
    """Write ``scene.xml``, ``quadrotor.xml`` and ``meshes/`` to ``out_dir``.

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
        rgba: Colour per mesh (default: the library colours, cycled).

    Returns:
        Path of ``scene.xml``.

    Raises:
        ValueError: For a bad layout or if the written scene fails to compile.

    """
    config = config or SceneConfig()
    out = Path(out_dir)
    mesh_dir = out / A.MESH_SUBDIR
    if not meshes:
        raise ValueError("a scene needs at least one landmark mesh")
    check_layout(positions, len(meshes), config.ground_half_size)
    footprints = [meshes[j % len(meshes)].footprint for j in range(len(positions))]
    check_authored_layout(positions, footprints, config.ground_half_size)
    colours = list(rgba) if rgba is not None else [A.USER_RGBA[i % len(A.USER_RGBA)] for i in range(len(meshes))]
    if len(colours) != len(meshes):
        raise ValueError(f"got {len(colours)} colours for {len(meshes)} meshes")
    quad_src = Path(quadrotor_mesh) if quadrotor_mesh else A.library_mesh_path(A.QUADROTOR_MESH)
    if not quad_src.is_file():
        raise ValueError(f"quadrotor mesh {quad_src} does not exist")
    mesh_dir.mkdir(parents=True, exist_ok=True)
    objects = []
    for info, colour in zip(meshes, colours, strict=True):
        file = f"{info.name}{A.MESH_EXT}"
        atomic_write(mesh_dir / file, lambda tmp, mesh=info.mesh: mesh.export(str(tmp)))
        objects.append(LandmarkObject(info.name, file, colour, info.watertight))
    quad_file = f"{A.QUADROTOR_MESH}{A.MESH_EXT}"
    if quad_src.resolve() != (mesh_dir / quad_file).resolve():
        atomic_write(mesh_dir / quad_file, lambda tmp: shutil.copyfile(quad_src, tmp))

    robot = new_spec(config, A.ROBOT_CLASS, A.MESH_SUBDIR)
    # to_xml compiles the spec, which resolves meshdir against the model file's folder.
    robot.modelfiledir = str(out)
    add_quadrotor(robot, config, quad_file)
    atomic_write_text(out / A.ROBOT_FILE, robot.to_xml())

    world = new_spec(config, "landmark_scene", A.MESH_SUBDIR)
    world.modelfiledir = str(out)
    add_world(world, config)
    add_landmarks(world, objects, positions, yaws)
    scene_path = out / A.SCENE_FILE
    atomic_write_text(scene_path, _with_include(world.to_xml(), A.ROBOT_FILE))
    try:
        mujoco.MjModel.from_xml_path(str(scene_path))
    except Exception as exc:  # mujoco's compile errors are plain exceptions
        raise ValueError(f"written scene {scene_path} does not compile: {exc}") from None
    return scene_path
