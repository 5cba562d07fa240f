"""Pinhole camera model: intrinsics from ``fovy``, projection and back-projection.

Conventions (OpenCV's): the camera frame has x to the right of the image, y down
the image and z along the optical axis; pixel ``(row, col)`` covers
``[col, col + 1) × [row, row + 1)`` in image coordinates ``(u, v)``, so its
centre is at ``(col + 0.5, row + 0.5)``. Depth is the z coordinate in the camera
frame (what a z-buffer stores), in metres. ``sim.mujoco`` converts MuJoCo's
OpenGL camera frame (y up, looking along −z) with :meth:`CameraPose.from_opengl`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Flips y and z: OpenGL camera axes (x right, y up, look along −z) -> OpenCV axes.
_GL_TO_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics.

    Attributes:
        fx: Focal length along image columns, pixels.
        fy: Focal length along image rows, pixels.
        cx: Principal point, column coordinate, pixels.
        cy: Principal point, row coordinate, pixels.
        width: Image width, pixels.
        height: Image height, pixels.

    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def matrix(self) -> np.ndarray:
        """The 3×3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def footprint_half_extent(self, distance: float) -> tuple[float, float]:
        """Half-width and half-height of the area seen at ``distance`` metres, metres."""
        return self.cx * distance / self.fx, self.cy * distance / self.fy


def intrinsics_from_fovy(fovy_deg: float, width: int, height: int) -> Intrinsics:
    """Intrinsics of a MuJoCo camera: vertical field of view ``fovy`` and square pixels.

    MuJoCo's ``fovy`` is the full vertical angle; the horizontal angle follows
    from the aspect ratio, so fx = fy = (height / 2) / tan(fovy / 2).

    Raises:
        ValueError: For a non-positive size or ``fovy`` outside (0, 180).

    """
    if not (isinstance(width, int) and isinstance(height, int)) or width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive integers, got {width}x{height}")
    if not (0.0 < fovy_deg < 180.0):
        raise ValueError(f"fovy must be in (0, 180) degrees, got {fovy_deg!r}")
    focal = 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)
    return Intrinsics(focal, focal, 0.5 * width, 0.5 * height, width, height)


@dataclass(frozen=True)
class CameraPose:
    """Camera-to-world transform in the OpenCV camera convention.

    Attributes:
        position: Camera centre in the world, (3,), metres.
        rotation: Rotation matrix (3, 3) whose columns are the camera axes in the world.

    """

    position: np.ndarray
    rotation: np.ndarray

    @classmethod
    def from_opengl(cls, position: np.ndarray, xmat: np.ndarray) -> CameraPose:
        """From a MuJoCo camera's ``cam_xpos`` and ``cam_xmat`` (OpenGL axes)."""
        rot = np.asarray(xmat, dtype=float).reshape(3, 3) @ _GL_TO_CV
        return cls(np.asarray(position, dtype=float).copy(), rot)

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> camera-frame points (..., 3)."""
        return (np.asarray(points, dtype=float) - self.position) @ self.rotation

    def camera_to_world(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> world points (..., 3)."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.position


def project(points_world: np.ndarray, intr: Intrinsics, pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into the image.

    Args:
        points_world: Points (..., 3), metres.
        intr: Intrinsics.
        pose: Camera pose.

    Returns:
        ``(uv, depth)``: image coordinates (..., 2) as ``(u, v)`` = (column, row)
        in pixels, and depth (...,) in metres (≤ 0 means behind the camera).

    """
    pc = pose.world_to_camera(points_world)
    depth = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx * pc[..., 0] / depth + intr.cx
        v = intr.fy * pc[..., 1] / depth + intr.cy
    return np.stack([u, v], axis=-1), depth


def pixel_rays(intr: Intrinsics) -> np.ndarray:
    """Camera-frame rays of every pixel centre scaled to unit depth, (H, W, 3)."""
    cols = (np.arange(intr.width) + 0.5 - intr.cx) / intr.fx
    rows = (np.arange(intr.height) + 0.5 - intr.cy) / intr.fy
    rays = np.empty((intr.height, intr.width, 3))
    rays[..., 0] = cols[None, :]
    rays[..., 1] = rows[:, None]
    rays[..., 2] = 1.0
    return rays


def backproject(uv: np.ndarray, depth: np.ndarray, intr: Intrinsics, pose: CameraPose) -> np.ndarray:
    """Image coordinates and depths -> world points (inverse of :func:`project`).

    Args:
        uv: Image coordinates (..., 2) as ``(u, v)`` in pixels.
        depth: Depths (...,), metres.
        intr: Intrinsics.
        pose: Camera pose.

    Returns:
        World points (..., 3), metres.

    """
    uv = np.asarray(uv, dtype=float)
    depth = np.asarray(depth, dtype=float)
    pc = np.stack([(uv[..., 0] - intr.cx) / intr.fx * depth, (uv[..., 1] - intr.cy) / intr.fy * depth, depth], axis=-1)
    return pose.camera_to_world(pc)


def backproject_pixels(
    rows: np.ndarray, cols: np.ndarray, depth: np.ndarray, intr: Intrinsics, pose: CameraPose
) -> np.ndarray:
    """World points of pixel centres ``(rows, cols)`` with their depths, (k, 3).

    :func:`backproject` of the centres ``(cols + 0.5, rows + 0.5)``, each
    camera-frame coordinate written straight into the array the rotation
    multiplies (the same operations on the same values, without the two
    intermediate stacks).
    """
    u, v = np.asarray(cols) + 0.5, np.asarray(rows) + 0.5
    depth = np.asarray(depth, dtype=float)
    pc = np.empty((*np.broadcast(u, v, depth).shape, 3))
    pc[..., 0] = (u - intr.cx) / intr.fx * depth
    pc[..., 1] = (v - intr.cy) / intr.fy * depth
    pc[..., 2] = depth
    return pose.camera_to_world(pc)
