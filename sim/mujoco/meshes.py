"""Loading, validating and normalizing landmark meshes (trimesh).

Every mesh that enters a scene, committed or user-supplied, goes through
:func:`load_mesh` and :func:`normalize_mesh`: base at z = 0, planar centre (the
area centroid of the convex hull of its ground projection, the same definition
the perception uses) at the origin, and optionally a given footprint.
"""

from __future__ import annotations

import hashlib
import io
import re
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from perception.detection import planar_centre

MESH_SUFFIXES: tuple[str, ...] = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
"""File types accepted for user meshes (read through trimesh)."""

MIN_EXTENT = 1e-3
"""Smallest size along any axis for a mesh to count as a solid object, metres."""

TEXT_SUFFIXES: tuple[str, ...] = (".obj", ".off")
"""Text mesh formats: read as UTF-8, else Latin-1 (any byte is valid), then parsed from memory."""

MAX_FACES = 200_000
"""MuJoCo's limit on the faces of one mesh (its compiler refuses more)."""

NAME_HASH_CHARS = 8
"""Hex digits of the hash that keeps names of non-ASCII file stems apart."""

_NAME_RE = re.compile(r"[^A-Za-z0-9_]+")


@dataclass(frozen=True)
class MeshInfo:
    """A validated, normalized mesh and what the scene needs to know about it.

    Attributes:
        name: Element name (from the file stem, made MJCF-safe).
        mesh: The normalized mesh.
        watertight: Whether it is closed (MuJoCo then computes a solid inertia;
            otherwise a shell inertia).
        footprint: Largest planar extent, metres.
        height: Height, metres.

    """

    name: str
    mesh: trimesh.Trimesh
    watertight: bool
    footprint: float
    height: float


def mesh_name(path: str | Path) -> str:
    """An MJCF-safe element name from a file path's stem, the same on every run.

    Non-ASCII letters are transliterated (``ä`` → ``a``) and such a stem gets a short
    hash of the original suffixed, so ``ä.obj`` and ``a.obj`` (or ``中.obj`` and
    ``文.obj``) keep different names.
    """
    original = Path(path).stem
    ascii_stem = unicodedata.normalize("NFKD", original).encode("ascii", "ignore").decode("ascii")
    stem = _NAME_RE.sub("_", ascii_stem).strip("_")
    if not original.isascii():
        digest = hashlib.sha256(original.encode("utf-8")).hexdigest()[:NAME_HASH_CHARS]
        stem = f"{stem}_{digest}" if stem else digest
    return stem if stem and not stem[0].isdigit() else f"mesh_{stem}"


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Read a mesh file and check it describes a solid object.

    Raises:
        ValueError: For a missing file or a directory, an unsupported type, a file
            trimesh cannot read as a mesh, more than :data:`MAX_FACES` faces, an empty
            mesh, non-finite vertices or a degenerate (flat or zero-size) mesh.

    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"mesh file {path} is a directory; give the mesh files themselves")
    if not path.is_file():
        raise ValueError(f"mesh file {path} does not exist")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"mesh file {path} has an unsupported type {path.suffix!r}; use one of {list(MESH_SUFFIXES)}")
    if path.stat().st_size == 0:
        raise ValueError(f"mesh file {path} is empty")
    if path.suffix.lower() == ".obj":
        check_obj_materials(path)
    try:
        loaded = _read_mesh(path)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(f"mesh file {path} is not a readable mesh: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"mesh file {path} is not a triangle mesh (got {type(loaded).__name__})")
    if len(loaded.faces) > MAX_FACES:
        raise ValueError(
            f"mesh file {path} has {len(loaded.faces)} faces, over MuJoCo's limit of {MAX_FACES} per mesh: "
            "decimate it below the limit (e.g. trimesh's simplify_quadric_decimation or Blender's Decimate)"
        )
    return check_mesh(loaded, str(path))


def check_obj_materials(path: Path) -> None:
    """An OBJ's material libraries and their texture images must exist (trimesh would drop them silently).

    Raises:
        ValueError: Naming the missing ``.mtl`` or image and the file that names it.

    """
    text = path.read_bytes().decode("latin-1")
    for line in text.splitlines():
        words = line.strip().split(maxsplit=1)
        if len(words) < 2 or words[0] != "mtllib":
            continue
        mtl = path.parent / words[1].strip()
        if not mtl.is_file():
            raise ValueError(
                f"material file {mtl} named by {path} is missing: put it beside the mesh, or delete the "
                "'mtllib' line to use the mesh untextured"
            )
        for entry in mtl.read_bytes().decode("latin-1").splitlines():
            parts = entry.strip().split()
            if parts and parts[0] in ("map_Kd", "map_Ka") and len(parts) > 1:
                image = mtl.parent / parts[-1]
                if not image.is_file():
                    raise ValueError(
                        f"texture file {image} named by {mtl} is missing: put it beside the material file, "
                        f"or delete its '{parts[0]}' line to use the mesh untextured"
                    )


def _read_mesh(path: Path) -> object:
    """Parse a mesh file with trimesh, decoding text formats ourselves.

    trimesh guesses the encoding of text that is not UTF-8 with the optional
    ``charset_normalizer``; decoding here (UTF-8, else Latin-1, which accepts any
    byte, e.g. a comment written in Latin-1) keeps a valid file readable without it.
    """
    suffix = path.suffix.lower()
    if suffix not in TEXT_SUFFIXES:
        return trimesh.load(str(path), force="mesh")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    resolver = trimesh.resolvers.FilePathResolver(str(path.parent))
    data = io.BytesIO(text.encode("utf-8"))
    return trimesh.load(data, file_type=suffix[1:], force="mesh", resolver=resolver)


def check_mesh(mesh: trimesh.Trimesh, what: str = "mesh") -> trimesh.Trimesh:
    """Validate an in-memory mesh (see :func:`load_mesh`) and return a cleaned copy."""
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise ValueError(f"{what} is empty (no vertices or faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{what} has non-finite vertex coordinates")
    mesh = mesh.copy()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise ValueError(f"{what} is degenerate: every face has zero area")
    extents = mesh.extents
    if np.any(extents < MIN_EXTENT):
        raise ValueError(
            f"{what} is degenerate: extents {np.round(extents, 6).tolist()} m, each must be >= {MIN_EXTENT} m"
        )
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    return mesh


def normalize_mesh(mesh: trimesh.Trimesh, footprint: float | None = None) -> trimesh.Trimesh:
    """Base at z = 0, planar centre at the origin, optional uniform scale.

    Args:
        mesh: A validated mesh.
        footprint: If given, the largest planar extent after scaling, metres.

    Returns:
        A normalized copy.

    """
    mesh = mesh.copy()
    if footprint is not None:
        if not (np.isfinite(footprint) and footprint > 0):
            raise ValueError(f"footprint must be a positive number of metres, got {footprint!r}")
        mesh.apply_scale(footprint / float(mesh.extents[:2].max()))
    centre = planar_centre(mesh.vertices[:, :2])
    mesh.apply_translation([-centre[0], -centre[1], -mesh.vertices[:, 2].min()])
    return mesh


def mesh_info(name: str, mesh: trimesh.Trimesh) -> MeshInfo:
    """Describe a normalized mesh."""
    return MeshInfo(name, mesh, bool(mesh.is_watertight), float(mesh.extents[:2].max()), float(mesh.extents[2]))


def load_user_meshes(paths: Sequence[str | Path], footprint: float | None = None) -> list[MeshInfo]:
    """Load, validate and normalize user meshes; names come from the file stems.

    Raises:
        ValueError: For no paths, duplicate names or any bad mesh (see :func:`load_mesh`).

    """
    if not paths:
        raise ValueError("give at least one mesh file")
    names = [mesh_name(p) for p in paths]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"duplicate mesh names {dupes}: rename the files so every stem is unique")
    return [mesh_info(n, normalize_mesh(load_mesh(p), footprint)) for n, p in zip(names, paths, strict=True)]
