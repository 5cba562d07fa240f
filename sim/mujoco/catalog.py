"""Object catalogs: the meshes landmarks (and distractors) show, by library name or by file.

A catalog entry is a library name (:data:`~sim.mujoco.assets.LANDMARK_LIBRARY`),
a mesh file (any of :data:`~sim.mujoco.meshes.MESH_SUFFIXES`) or a folder of them
(an authored scene's ``meshes/``: its files in name order, the quadrotor's left
out). Every file goes through the checks and the normalization of
``scripts/author_scene.py`` (:func:`~sim.mujoco.meshes.load_mesh`,
:func:`~sim.mujoco.meshes.normalize_mesh`): base at z = 0, planar centre at the
origin, sizes in metres as given (or scaled to ``footprint``).

What the sensor chain knows per object comes from the object itself:

- the truncated-landmark footprint reach is measured on each object's mesh in
  the compiled model (:func:`sim.mujoco.sensor.footprint_reach`), library or not;
- the per-object calibration terms (the shared part of V,
  ``FidelityConfig.shared_by_object``) are keyed by library object: a mesh with
  the library object's shape (same vertices and faces within
  :data:`SAME_SHAPE_TOL`, whatever its file is called) takes that object's terms;
  any other mesh has no calibration of its own and takes the preset's pooled
  default, ``FidelityConfig.shared_variance`` (the value the library's bucket,
  never seen by the calibration, takes too).

A file that is already normalized (within :data:`SAME_SHAPE_TOL`) and that MuJoCo
reads itself (STL) is handed to MuJoCo as it is, so the library's own files given
as paths build the very model the library names build; any other mesh goes to
MuJoCo in memory, normalized.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import trimesh

from sim.io import read_json_file
from sim.mujoco import assets
from sim.mujoco.config import SceneConfig
from sim.mujoco.fidelity import FidelityConfig
from sim.mujoco.meshes import MESH_SUFFIXES, MeshInfo, load_mesh, mesh_info, mesh_name, normalize_mesh
from sim.mujoco.scene import LandmarkObject, library_objects

MAX_TEXTURE_PX = 1024
"""Largest side of a texture image handed to MuJoCo, pixels (larger ones are downscaled: the
downward camera sees an object over a few dozen pixels)."""

WHITE: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
"""Material colour of a textured object (MuJoCo multiplies the texture by it)."""

SAME_SHAPE_TOL = 1e-6
"""Largest vertex difference for two meshes to count as the same shape, metres (1 µm)."""

DIRECT_SUFFIXES: tuple[str, ...] = (".stl",)
"""Mesh files MuJoCo reads as they are when they are already normalized."""

CatalogEntry = str | Path | LandmarkObject
"""A library name, a mesh file, a folder of mesh files, or an object already resolved."""


def expand_catalog(entries: Sequence[CatalogEntry] | str | Path) -> list[CatalogEntry]:
    """Entries with every folder replaced by its mesh files (name order, the quadrotor's left out).

    Raises:
        ValueError: For no entries, or a folder that holds no mesh file.

    """
    if isinstance(entries, str | Path | LandmarkObject):
        entries = [entries]
    entries = list(entries)
    if not entries:
        raise ValueError(
            f"give at least one landmark object: a library name {list(assets.LANDMARK_LIBRARY)}, "
            "a mesh file or a folder"
        )
    out: list[CatalogEntry] = []
    for entry in entries:
        if isinstance(entry, LandmarkObject) or (isinstance(entry, str) and entry in assets.LANDMARK_LIBRARY):
            out.append(entry)
            continue
        path = Path(entry)
        if path.is_dir():
            files = sorted(
                p
                for p in path.iterdir()
                if p.is_file()
                and p.suffix.lower() in MESH_SUFFIXES
                and not p.name.startswith(".")
                and p.stem != assets.QUADROTOR_MESH
            )
            if not files:
                raise ValueError(
                    f"object folder {path} holds no mesh file ({', '.join(MESH_SUFFIXES)}); "
                    "give mesh files or a folder of them"
                )
            out.extend(files)
        elif isinstance(entry, str) and not path.exists() and path.suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(
                f"unknown library object {entry!r} (and no such file); choose from {list(assets.LANDMARK_LIBRARY)} "
                f"or give a mesh file ({', '.join(MESH_SUFFIXES)})"
            )
        else:
            out.append(path)
    return out


@functools.cache
def _library_shapes() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Vertices and faces of each committed library mesh, as trimesh reads the file."""
    shapes = {}
    for name in assets.LANDMARK_LIBRARY:
        mesh = trimesh.load(str(assets.library_mesh_path(name)), force="mesh")
        shapes[name] = (np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces))
    return shapes


def same_shape(a: trimesh.Trimesh, vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether ``a`` has these faces and vertices (within :data:`SAME_SHAPE_TOL`)."""
    return (
        a.vertices.shape == vertices.shape
        and a.faces.shape == faces.shape
        and np.array_equal(a.faces, faces)
        and float(np.abs(a.vertices - vertices).max()) <= SAME_SHAPE_TOL
    )


def library_match(mesh: trimesh.Trimesh) -> str | None:
    """The library object with this (normalized) mesh's shape, or None."""
    for name, (vertices, faces) in _library_shapes().items():
        if same_shape(mesh, vertices, faces):
            return name
    return None


def mesh_texture(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray] | None:
    """The texture image (H, W, 3) uint8 and per-vertex texture coordinates (MuJoCo's v) of a mesh, or None.

    trimesh reads an OBJ's ``map_Kd`` image (``SimpleMaterial.image``) and a glTF's base
    colour texture (``PBRMaterial.baseColorTexture``), with v = 0 at the image's bottom
    row; MuJoCo's v = 0 is its top row, hence 1 − v.
    """
    visual = mesh.visual
    if getattr(visual, "kind", None) != "texture" or visual.uv is None or len(visual.uv) != len(mesh.vertices):
        return None
    material = visual.material
    image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
    if image is None:
        return None
    rgb = np.asarray(image.convert("RGB"), dtype=np.uint8)
    side = max(rgb.shape[:2])
    if side > MAX_TEXTURE_PX:
        scale = MAX_TEXTURE_PX / side
        size = (max(1, round(rgb.shape[1] * scale)), max(1, round(rgb.shape[0] * scale)))
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    uv = np.asarray(visual.uv, dtype=float)
    return np.ascontiguousarray(rgb), np.c_[uv[:, 0], 1.0 - uv[:, 1]]


def mesh_colour(mesh: trimesh.Trimesh) -> tuple[float, float, float, float] | None:
    """The main colour a mesh file gives itself (face or vertex colours, a material's diffuse colour), or None."""
    visual = mesh.visual
    colour = None
    if getattr(visual, "kind", None) in ("face", "vertex"):
        colour = visual.main_color
    elif getattr(visual, "kind", None) == "texture":
        material = visual.material
        colour = getattr(material, "baseColorFactor", None)
        if colour is None:
            colour = getattr(material, "diffuse", None)
    if colour is None:
        return None
    rgba = np.asarray(colour, dtype=float).ravel()[:4]
    rgba = rgba / 255.0 if rgba.max() > 1.0 else rgba
    return (float(rgba[0]), float(rgba[1]), float(rgba[2]), 1.0)


def appearance(
    mesh: trimesh.Trimesh, index: int, palette: Sequence[tuple[float, float, float, float]] = assets.USER_RGBA
) -> tuple[tuple[float, float, float, float], str | None, tuple[np.ndarray, np.ndarray] | None]:
    """``(rgba, calibration, texture)`` of a normalized mesh, the ``index``-th of its catalog.

    A library shape takes its library colour and calibration; else a texture shows
    as it is (white material); else the mesh's own colour; else the palette's, cycled.
    """
    calibration = library_match(mesh)
    if calibration:
        return assets.LANDMARK_RGBA[calibration], calibration, None
    texture = mesh_texture(mesh)
    if texture is not None:
        return WHITE, None, texture
    return mesh_colour(mesh) or palette[index % len(palette)], None, None


def check_object_size(info: MeshInfo, scene: SceneConfig, what: str) -> None:
    """An object must fit in the camera's view and stay below the camera.

    Raises:
        ValueError: For an object wider than the footprint of the downward camera
            or as tall as the flight altitude (a mesh in millimetres, say).

    """
    cam = scene.camera
    view = 2.0 * cam.footprint_half_side
    if info.footprint > view:
        raise ValueError(
            f"{what} is {info.footprint:.3g} m wide, wider than the camera's {view:g} m view: "
            "give meshes in metres or scale them (object_footprint / --object-footprint)"
        )
    if info.height >= cam.altitude - scene.znear:
        raise ValueError(
            f"{what} is {info.height:.3g} m tall, as tall as the camera's {cam.altitude:g} m altitude: "
            "give meshes in metres or scale them (object_footprint / --object-footprint)"
        )


def load_object(
    path: Path,
    index: int,
    footprint: float | None = None,
    scene: SceneConfig | None = None,
    palette: Sequence[tuple[float, float, float, float]] = assets.USER_RGBA,
) -> LandmarkObject:
    """One mesh file as a catalog object (validated, normalized, size-checked).

    Args:
        path: Mesh file.
        index: Its place in the catalog (picks the colour of an uncalibrated object).
        footprint: Scale it to this largest planar extent, metres (None: keep its size).
        scene: The scene it must fit (default: the environment's).
        palette: Colours an object that is no library shape cycles through.

    Raises:
        ValueError: For a bad mesh (see :func:`~sim.mujoco.meshes.load_mesh`) or a bad size.

    """
    name = mesh_name(path)
    loaded = load_mesh(path)
    info = mesh_info(name, normalize_mesh(loaded, footprint))
    check_object_size(info, scene or SceneConfig(), f"object {path}")
    rgba, calibration, texture = appearance(info.mesh, index, palette)
    direct = (
        texture is None
        and path.suffix.lower() in DIRECT_SUFFIXES
        and same_shape(trimesh.load(str(path), force="mesh"), info.mesh.vertices, info.mesh.faces)
    )
    if direct:
        return LandmarkObject(name, str(path.resolve()), rgba, info.watertight, calibration)
    image, texcoords = texture if texture is not None else (None, None)
    return LandmarkObject(name, str(path), rgba, info.watertight, calibration, info.mesh, image, texcoords)


def apply_calibration(
    fidelity: FidelityConfig, objects: Sequence[LandmarkObject], path: str | Path
) -> tuple[FidelityConfig, list[LandmarkObject]]:
    """A catalog's own calibration (``variance_calibration --fidelity P --objects ...``) on a preset.

    Its per-object shared parts and truncation terms join the preset's (an object of the
    file takes its own, by name) and its pooled shared value becomes the default of the rest.

    Raises:
        ValueError: For a missing or malformed file, or one made for another preset.

    """
    data = read_json_file(path, "catalog calibration")
    shared = data.get("shared_by_object") if isinstance(data, dict) else None
    pooled = data.get("shared_variance") if isinstance(data, dict) else None
    if not isinstance(shared, dict) or not isinstance(pooled, int | float) or isinstance(pooled, bool):
        raise ValueError(
            f"catalog calibration {path} needs 'shared_by_object' and 'shared_variance' "
            "(write it with `python -m policies.experiments.variance_calibration --fidelity P --objects ...`)"
        )
    if data.get("preset") != fidelity.name:
        raise ValueError(f"catalog calibration {path} is of preset {data.get('preset')!r}, not {fidelity.name!r}")
    pairs = dict(fidelity.shared_by_object)
    pairs.update({str(k): float(v) for k, v in shared.items()})
    fidelity = replace(fidelity, shared_by_object=tuple(sorted(pairs.items())), shared_variance=float(pooled))
    cut = data.get("truncated_by_object", {})  # optional: without it the preset's truncation terms stay
    if not isinstance(cut, dict):
        raise ValueError(f"catalog calibration {path}: 'truncated_by_object' must map object names to m²")
    if cut:
        terms = dict(fidelity.truncated_by_object)
        terms.update({str(k): float(v) for k, v in cut.items()})
        fidelity = replace(fidelity, truncated_by_object=tuple(sorted(terms.items())))
    out = [replace(o, calibration=o.name) if o.name in shared else o for o in objects]
    return fidelity, out


def resolve_objects(
    objects: Sequence[CatalogEntry] | str | Path = assets.LANDMARK_LIBRARY,
    footprint: float | None = None,
    scene: SceneConfig | None = None,
    palette: Sequence[tuple[float, float, float, float]] = assets.USER_RGBA,
) -> list[LandmarkObject]:
    """A catalog as the scene builder's objects (see the module docstring).

    Args:
        objects: Library names, mesh files, folders of mesh files (or resolved objects), in order.
        footprint: Scale every mesh file to this largest planar extent, metres
            (None: the files' own sizes, in metres; library objects are never scaled).
        scene: The scene the objects must fit (camera view and altitude).
        palette: Colours the objects that are no library shapes cycle through (the
            landmarks' :data:`~sim.mujoco.assets.USER_RGBA`; a distractor catalog's
            :data:`~sim.mujoco.assets.DISTRACTOR_RGBA`).

    Raises:
        ValueError: For an unknown name, a missing, unreadable or degenerate mesh, an
            empty folder, an object too large for the camera, or two objects of one name.

    """
    objects_out: list[LandmarkObject] = []
    for i, entry in enumerate(expand_catalog(objects)):
        if isinstance(entry, LandmarkObject):
            objects_out.append(entry)
        elif isinstance(entry, str):
            objects_out.append(library_objects([entry])[0])
        else:
            objects_out.append(load_object(entry, i, footprint, scene, palette))
    names = [o.name for o in objects_out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"duplicate object names {dupes} in the catalog: rename the files so every stem is unique")
    return objects_out
