"""How many pixels a landmark's object can fill in the downward camera: the RGB detector's size model.

Two objects that touch in the image make one blob; the detector tells it from one object by
its area (:func:`perception.rgb_detector.drop_merged`), against the most an object's own mesh
can fill where the blob lies (docs/METHOD.md §7, "Merged blobs").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from perception.association import Silhouettes
from perception.camera import intrinsics_from_fovy
from sim.mujoco import assets
from sim.mujoco.config import CameraConfig
from sim.mujoco.scene import geom_vertices_in_body


@dataclass(frozen=True)
class SilhouetteGrid:
    """Where :func:`silhouette_pixels` evaluates an object's silhouette.

    Attributes:
        radii: Planar distances of the object from the camera's nadir, as
            fractions of the footprint's half-diagonal (a view's corner is 1;
            a tilted body sees a little past it).
        headings: Headings of the object per distance, over a full turn.
        supersample: Rasterization resolution per image pixel and axis.
        max_faces: Meshes with more faces are bounded by their convex hull
            instead (a looser bound that costs the same for any mesh).

    """

    radii: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.25)
    headings: int = 12
    supersample: int = 4
    max_faces: int = 5000


def silhouette_pixels(
    model: mujoco.MjModel, geom: int, camera: CameraConfig, grid: SilhouetteGrid = SilhouetteGrid()
) -> tuple[np.ndarray, np.ndarray]:
    """The most pixels a landmark mesh geom can fill in the level downward camera, by distance from the nadir.

    The mesh is projected through the pinhole from the camera's altitude with
    its base on the ground, at each of ``grid.radii`` and ``grid.headings``, and
    its triangles rasterized (OpenCV, ``grid.supersample``² samples a pixel):
    the image area of the object itself, holes and concavities included. Over
    ``grid.max_faces`` faces the projection's convex hull is used instead.

    Returns:
        ``(radii in metres (k,), pixels (k,))``: the largest area over the headings at each distance.

    """
    intr = intrinsics_from_fovy(camera.fovy_deg, camera.resolution, camera.resolution)
    h = float(camera.altitude)
    verts = geom_vertices_in_body(model, geom)
    mesh = int(model.geom_dataid[geom])
    start, count = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
    faces = np.asarray(model.mesh_face[start : start + count], dtype=np.int64)
    hull_only = count > grid.max_faces
    if hull_only:
        verts = verts[ConvexHull(verts).vertices]
    half_diagonal = camera.footprint_half_side * math.sqrt(2.0)
    radii = np.array(grid.radii, dtype=float) * half_diagonal
    angles = np.linspace(0.0, 2.0 * math.pi, grid.headings, endpoint=False)
    ss = grid.supersample
    depth = h - verts[:, 2]
    if np.any(depth <= 0):
        raise ValueError(f"geom {geom}: an object as tall as the camera's altitude ({h:g} m) cannot be seen from above")
    out = np.zeros(len(radii))
    for k, r in enumerate(radii):
        for a in angles:
            c, s = math.cos(a), math.sin(a)
            x = c * verts[:, 0] - s * verts[:, 1] + r
            y = s * verts[:, 0] + c * verts[:, 1]
            uv = np.stack([intr.fx * x / depth, intr.fy * y / depth], axis=1)
            if hull_only:
                area = float(ConvexHull(uv).volume)
            else:
                low = np.floor(uv.min(axis=0)) - 1.0
                pts = np.rint((uv - low) * ss).astype(np.int32)
                size = pts.max(axis=0) + 2
                canvas = np.zeros((int(size[1]), int(size[0])), dtype=np.uint8)
                for tri in pts[faces]:  # one at a time: fillPoly would XOR the overlaps of front and back faces
                    cv2.fillConvexPoly(canvas, tri, 1)
                area = float(np.count_nonzero(canvas)) / ss**2
            out[k] = max(out[k], area)
    return radii, out


_silhouette_memo: dict[tuple[bytes, CameraConfig], tuple[np.ndarray, np.ndarray]] = {}
"""Silhouette bounds by mesh geometry and camera: every env of a process builds the same few objects."""


def landmark_silhouettes(model: mujoco.MjModel, n_landmarks: int, camera: CameraConfig) -> Silhouettes:
    """Each landmark geom's :func:`silhouette_pixels` (once per mesh and camera), the detector's size model."""
    rows, radii = [], np.array([0.0])
    for j in range(n_landmarks):
        geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, assets.landmark_geom(j))
        mesh = int(model.geom_dataid[geom])
        start = int(model.mesh_faceadr[mesh])
        faces = model.mesh_face[start : start + int(model.mesh_facenum[mesh])]
        key = (geom_vertices_in_body(model, geom).tobytes() + np.asarray(faces).tobytes(), camera)
        if key not in _silhouette_memo:
            _silhouette_memo[key] = silhouette_pixels(model, geom, camera)
        radii, pixels = _silhouette_memo[key]
        rows.append(pixels)
    return Silhouettes(radii, np.array(rows).reshape(n_landmarks, len(radii)))
