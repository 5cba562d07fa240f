"""Every name and asset path of the MuJoCo scenes, in one place.

The scene builder, the renderer, the environment, the scripts and the tests
refer to bodies, geoms, cameras, classes, geom groups and files only through
these constants, so renaming anything is a one-line change.
"""

from __future__ import annotations

from pathlib import Path

ASSET_PACKAGE = "asset_files"
"""Name of the asset folder inside ``sim/mujoco/`` of an installed wheel (``pyproject.toml`` maps ``assets/`` there)."""

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The repository root of a checkout (``assets/`` lives beside ``sim/``)."""


def find_assets_dir() -> Path:
    """The asset folder: shipped inside the installed package, else ``assets/`` of the checkout."""
    installed = Path(__file__).resolve().parent / ASSET_PACKAGE
    if (installed / "scene.xml").is_file():
        return installed
    return REPO_ROOT / "assets"


ASSETS_DIR = find_assets_dir()
"""Menagerie-style asset folder: ``scene.xml`` includes ``quadrotor.xml``."""

MESH_SUBDIR = "meshes"
"""Mesh folder name inside an asset folder (the MJCF ``meshdir``)."""

MESH_DIR = ASSETS_DIR / MESH_SUBDIR
"""The committed meshes, written by ``scripts/make_assets.py``."""
TWIN_SUBDIR = "twin"
"""Folder of the 2-D twins' calibrations inside an asset folder."""
TWIN_DIR = ASSETS_DIR / TWIN_SUBDIR
"""The committed twin calibrations, ``<preset>.json`` (``python -m policies.experiments.twin_calibration``)."""

SCENE_FILE = "scene.xml"
"""File name of a scene (world + landmarks), which includes :data:`ROBOT_FILE`."""

ROBOT_FILE = "quadrotor.xml"
"""File name of the robot alone."""

MESH_EXT = ".stl"
"""Format of the committed meshes (binary STL: small and read by MuJoCo directly)."""

LANDMARK_LIBRARY: tuple[str, ...] = ("crate", "barrel", "cone", "rock", "tyre", "bucket")
"""The committed landmark objects, in the order landmarks are assigned to them."""

QUADROTOR_MESH = "quadrotor"
"""Mesh name of the quadrotor's visual."""

LANDMARK_RGBA: dict[str, tuple[float, float, float, float]] = {
    "crate": (0.62, 0.42, 0.22, 1.0),
    "barrel": (0.15, 0.35, 0.70, 1.0),
    "cone": (0.95, 0.45, 0.05, 1.0),
    "rock": (0.50, 0.50, 0.47, 1.0),
    "tyre": (0.12, 0.12, 0.12, 1.0),
    "bucket": (0.20, 0.65, 0.30, 1.0),
}
"""Colours of the library objects; user meshes cycle through these."""

USER_RGBA: tuple[tuple[float, float, float, float], ...] = tuple(LANDMARK_RGBA.values())
"""Colours user meshes cycle through."""

DISTRACTOR_RGBA: tuple[tuple[float, float, float, float], ...] = (
    (0.55, 0.25, 0.65, 1.0),
    (0.90, 0.30, 0.60, 1.0),
    (0.10, 0.75, 0.80, 1.0),
    (0.85, 0.80, 0.10, 1.0),
)
"""Colours the meshes of a distractor catalog of its own cycle through (purple, pink, cyan, yellow: apart
from the library's and the grass's chromaticities); library shapes keep their library colour."""

# -- element names ---------------------------------------------------------------------
FLOOR_GEOM = "floor"
SENSOR_FLOOR_GEOM = "sensor_floor"
"""The part of the ground that the downward camera's depth and segmentation pass draws (sim.mujoco.sensor)."""
VIEW_FLOOR_GEOM = "view_floor"
"""The same part of the ground, textured, that the dataset's RGB pass draws (sim.mujoco.dataset)."""
QUADROTOR_BODY = "quadrotor"
DOWN_CAMERA = "downward"
"""The quadrotor's downward depth + segmentation camera."""
CHASE_CAMERA = "chase"
"""Third-person camera following the quadrotor, for videos."""
SUN_LIGHT = "sun"

# -- default classes (Menagerie convention: visual and collision classes) ----------------
ROBOT_CLASS = "quadrotor"
LANDMARK_CLASS = "landmark"
VISUAL_CLASS = "visual"
COLLISION_CLASS = "collision"

# -- geom groups: which camera sees what --------------------------------------------------
GROUP_WORLD = 0
"""Floor: seen by every camera."""
GROUP_ROBOT_VISUAL = 1
"""Quadrotor visuals: hidden from its own downward camera."""
GROUP_LANDMARK_VISUAL = 2
"""Landmark visuals."""
GROUP_COLLISION = 3
"""Collision geoms: never rendered."""
GROUP_SENSOR_FLOOR = 4
"""The sensor floor: drawn in place of the floor by the downward camera's depth and segmentation pass only."""
GROUP_VIEW_FLOOR = 5
"""The view floor: the ground's central square, textured, drawn in place of the floor by the dataset's RGB pass."""

DOWN_CAMERA_GROUPS: tuple[int, ...] = (GROUP_WORLD, GROUP_LANDMARK_VISUAL)
CHASE_CAMERA_GROUPS: tuple[int, ...] = (GROUP_WORLD, GROUP_ROBOT_VISUAL, GROUP_LANDMARK_VISUAL)


def landmark_body(j: int) -> str:
    """Body name of landmark ``j``."""
    return f"landmark_{j}"


def landmark_geom(j: int) -> str:
    """Visual geom name of landmark ``j`` (its segmentation identity)."""
    return f"landmark_{j}_visual"


def landmark_collision_geom(j: int) -> str:
    """Collision geom name of landmark ``j``."""
    return f"landmark_{j}_collision"


def distractor_body(k: int) -> str:
    """Body name of distractor ``k`` (an object that is no landmark)."""
    return f"distractor_{k}"


def distractor_geom(k: int) -> str:
    """Visual geom name of distractor ``k`` (rendered by the downward camera, no landmark label)."""
    return f"distractor_{k}_visual"


DISTRACTOR_CLASS = "distractor"
"""Default class of the distractors' visual geoms."""

SCENE_MANIFEST = "world.json"
"""What ``scripts/author_scene.py`` writes beside ``scene.xml``: the scene's objects, layout,
distractors and ground, read back by ``--scene`` (:func:`sim.mujoco.authoring.read_scene`)."""


def object_texture(name: str) -> str:
    """Texture asset name of catalog object ``name`` (its mesh's image)."""
    return f"{name}_texture"


OBSTACLE_MATERIAL = "obstacle"
"""Material of the exploration scene's obstacle meshes."""


def obstacle_mesh(k: int) -> str:
    """Mesh asset name of obstacle block ``k`` (exploration scene)."""
    return f"obstacle_{k}"


def obstacle_geom(k: int) -> str:
    """Geom name of obstacle block ``k`` (exploration scene)."""
    return f"obstacle_{k}_visual"


def library_mesh_path(name: str) -> Path:
    """Path of a committed library mesh.

    Raises:
        ValueError: For a name outside :data:`LANDMARK_LIBRARY` and the quadrotor.

    """
    if name not in LANDMARK_LIBRARY and name != QUADROTOR_MESH:
        raise ValueError(f"unknown library object {name!r}; choose from {list(LANDMARK_LIBRARY)}")
    return MESH_DIR / f"{name}{MESH_EXT}"
