"""The committed asset library: how every mesh and the example scene under ``assets/`` are made.

Every mesh is built from trimesh primitives, revolved profiles or a convex hull,
then normalized (base at z = 0, planar centre at the origin) and saved as binary
STL; :func:`write_assets` writes the meshes, ``scene.xml``, ``quadrotor.xml``, a
README and a LICENSE into a folder. ``scripts/make_assets.py`` runs it on
``assets/``, and the tests run it on a temporary folder and compare the result
with the committed files byte for byte, so the two cannot drift apart.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from trimesh import creation

from sim.io import atomic_write, atomic_write_text
from sim.markdown import Column, markdown_table
from sim.mujoco import assets
from sim.mujoco.authoring import write_scene_files
from sim.mujoco.config import SceneConfig
from sim.mujoco.meshes import MeshInfo, check_mesh, mesh_info, normalize_mesh

SECTIONS = 24
"""Segments around revolved meshes (small files, smooth enough at 4 cm a pixel)."""
ROCK_SEED = 7
"""Seed of the rock's random hull (fixed so the asset is reproducible)."""
EXAMPLE_LAYOUT = np.array([[-3.0, 2.0], [0.0, 3.0], [3.0, 2.0], [-3.0, -2.0], [0.0, -3.0], [3.0, -2.0]])
"""Positions of the example scene's landmarks, metres (one of each library object)."""


def revolve(profile: list[tuple[float, float]]) -> trimesh.Trimesh:
    """A solid of revolution about z from an (r, z) profile that starts and ends on the axis."""
    return creation.revolve(np.array(profile, dtype=float), sections=SECTIONS)


def box(extents: tuple[float, float, float], centre: tuple[float, float, float]) -> trimesh.Trimesh:
    """An axis-aligned box of ``extents`` centred at ``centre``, metres."""
    return creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


def crate() -> trimesh.Trimesh:
    """Wooden crate: a 0.50 m box under a 0.54 m lid (the lid is the widest part)."""
    return trimesh.util.concatenate([box((0.50, 0.50, 0.42), (0, 0, 0.21)), box((0.54, 0.54, 0.04), (0, 0, 0.44))])


def barrel() -> trimesh.Trimesh:
    """Oil drum: a 0.56 m wide, 0.88 m tall cylinder with a chamfered lid and a recessed top."""
    # Straight walls up to the rim: a bulge below the rim would hide the far side from a tilted view.
    return revolve([(0, 0), (0.28, 0), (0.28, 0.85), (0.26, 0.88), (0.24, 0.88), (0.23, 0.86), (0, 0.86)])


def cone() -> trimesh.Trimesh:
    """Traffic cone: a 0.44 m square base plate and a 0.68 m cone."""
    body = revolve([(0, 0.04), (0.17, 0.04), (0.03, 0.72), (0, 0.72)])
    return trimesh.util.concatenate([box((0.44, 0.44, 0.04), (0, 0, 0.02)), body])


def rock() -> trimesh.Trimesh:
    """Rock: convex hull of three jittered rings (base, shoulder, top), about 0.6 m wide."""
    rng = np.random.default_rng(ROCK_SEED)
    points = []
    for z, radius, count in ((0.0, 0.30, 11), (0.13, 0.19, 9), (0.24, 0.08, 6)):
        angles = np.sort(rng.uniform(0, 2 * np.pi, count))
        r = radius * rng.uniform(0.85, 1.1, count)
        points.append(np.stack([r * np.cos(angles), 0.8 * r * np.sin(angles), z + rng.uniform(0, 0.03, count)], 1))
    return trimesh.convex.convex_hull(np.concatenate(points))


def tyre() -> trimesh.Trimesh:
    """Tyre lying flat: a torus of major radius 0.30 m and tube radius 0.11 m."""
    return creation.torus(major_radius=0.30, minor_radius=0.11, major_sections=SECTIONS, minor_sections=12)


def bucket() -> trimesh.Trimesh:
    """Bucket: an open frustum widening to a 0.54 m rim at 0.45 m, with a recessed inside."""
    # Widest at the rim: every tilted view of the FoV still sees the whole footprint.
    return revolve(
        [(0, 0), (0.20, 0), (0.26, 0.42), (0.27, 0.42), (0.27, 0.45), (0.245, 0.45), (0.19, 0.06), (0, 0.06)]
    )


def quadrotor() -> trimesh.Trimesh:
    """Quadrotor: hub, two crossed arms, four motors and four rotor discs, 0.7 m across."""
    parts = [box((0.24, 0.24, 0.08), (0, 0, 0.04))]
    for angle in (np.pi / 4, -np.pi / 4):
        arm = box((0.70, 0.04, 0.03), (0, 0, 0.05))
        arm.apply_transform(trimesh.transformations.rotation_matrix(angle, [0, 0, 1]))
        parts.append(arm)
    for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        x, y = 0.35 * sx / np.sqrt(2), 0.35 * sy / np.sqrt(2)
        move = trimesh.transformations.translation_matrix
        parts.append(creation.cylinder(0.03, 0.05, sections=12, transform=move((x, y, 0.08))))
        parts.append(creation.cylinder(0.13, 0.01, sections=SECTIONS, transform=move((x, y, 0.11))))
    return trimesh.util.concatenate(parts)


BUILDERS = {"crate": crate, "barrel": barrel, "cone": cone, "rock": rock, "tyre": tyre, "bucket": bucket}
"""Landmark library builders, one per name in :data:`~sim.mujoco.assets.LANDMARK_LIBRARY`."""

LICENSE_TEXT = """The meshes and scenes in this folder were authored procedurally by
scripts/make_assets.py (trimesh primitives, revolved profiles and convex hulls)
for this project. They are released under the same MIT license as the code.
"""


def readme(infos: dict[str, MeshInfo]) -> str:
    """The asset folder's README: layout, classes and one table row per mesh."""
    lines = [
        "# Assets",
        "",
        "MuJoCo Menagerie layout: `scene.xml` (ground, sun, one of each landmark) includes",
        "`quadrotor.xml` (the robot with its downward and chase cameras); meshes are in `meshes/`.",
        "Classes: `quadrotor_visual` / `landmark_visual` (group 1 / 2, no contacts) and",
        "`*_collision` (group 3, hidden). Everything here is written by `scripts/make_assets.py`;",
        "edit that script, not these files. View with `python -m mujoco.viewer --mjcf assets/scene.xml`.",
        "",
        "",
    ]
    columns = [
        Column("mesh", lambda item: item[0]),
        Column("how it was made", lambda item: (BUILDERS.get(item[0]) or quadrotor).__doc__.strip().rstrip(".")),
        Column("footprint (m)", lambda item: item[1].footprint, ".2f"),
        Column("height (m)", lambda item: item[1].height, ".2f"),
        Column("faces", lambda item: len(item[1].mesh.faces)),
        Column("watertight", lambda item: item[1].watertight),
    ]
    return "\n".join(lines) + markdown_table(columns, infos.items())


def library_meshes() -> tuple[dict[str, MeshInfo], MeshInfo]:
    """The validated, normalized landmark meshes (by name, library order) and the quadrotor's."""
    infos = {
        name: mesh_info(name, normalize_mesh(check_mesh(BUILDERS[name](), name))) for name in assets.LANDMARK_LIBRARY
    }
    quad = mesh_info(assets.QUADROTOR_MESH, normalize_mesh(check_mesh(quadrotor(), assets.QUADROTOR_MESH)))
    return infos, quad


def write_assets(out: str | Path, config: SceneConfig | None = None) -> Path:
    """Write the asset library into the folder ``out`` (created; files of the same names replaced).

    Args:
        out: Asset folder.
        config: Scene settings (default: the environment's, as committed).

    Returns:
        Path of the written ``scene.xml``.

    """
    out = Path(out)
    mesh_dir = out / assets.MESH_SUBDIR
    mesh_dir.mkdir(parents=True, exist_ok=True)
    infos, quad = library_meshes()
    quad_path = mesh_dir / f"{assets.QUADROTOR_MESH}{assets.MESH_EXT}"
    atomic_write(quad_path, lambda tmp: quad.mesh.export(str(tmp)))
    rgba = [assets.LANDMARK_RGBA[n] for n in assets.LANDMARK_LIBRARY]
    scene = write_scene_files(
        out, list(infos.values()), EXAMPLE_LAYOUT, config=config, quadrotor_mesh=quad_path, rgba=rgba
    )
    atomic_write_text(out / "README.md", readme({**infos, assets.QUADROTOR_MESH: quad}))
    atomic_write_text(out / "LICENSE", LICENSE_TEXT)
    return scene
