"""Landmark detection from segmentation + depth: one planar centre per landmark.

Each landmark's pixels (from the segmentation image) are back-projected with
their depths into a world point cloud; the landmark's planar position is the
area centroid of the convex hull of the cloud's ground projection. The hull,
unlike the mean of the points, does not lean towards the side faces a tilted
view shows more of: for the convex-footprint objects of the library, what the
camera sees from above spans the whole footprint.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

try:  # SciPy's Qhull wrapper, under ConvexHull (hull_vertices)
    from scipy.spatial._qhull import _Qhull
except ImportError:  # pragma: no cover - another SciPy layout: ConvexHull does the same
    _Qhull = None

from perception.camera import CameraPose, Intrinsics, backproject_pixels

BACKGROUND = -1
"""Segmentation value of pixels that show no landmark."""

_ALL, _HEAD, _TAIL = slice(None), slice(None, -1), slice(1, None)
_NEIGHBOUR_PAIRS = (((_ALL, _HEAD), (_ALL, _TAIL)), ((_HEAD, _ALL), (_TAIL, _ALL)))
"""The two pixels of every pair of 4-neighbours as two views of an image: along the rows, then down the columns."""


CENTRES = ("hull", "mean")
"""How a detection's planar centre is computed (:attr:`DetectionConfig.centre`)."""


@dataclass(frozen=True)
class DetectionConfig:
    """How pixels become detections.

    Attributes:
        min_pixels: Fewest pixels a landmark needs to count as detected; below
            it the centre is too unreliable (and a single pixel says nothing
            about the footprint).
        reject_truncated: Drop landmarks whose mask touches the image border
            (partly outside the view): their centre is biased towards the image.
        reject_occluded: Drop landmarks that another, nearer landmark partly hides.
        occlusion_margin: Depth step that counts a neighbouring landmark pixel
            as in front, metres (guards against z-buffer ties).
        centre: How the back-projected points become the planar centre, one of
            :data:`CENTRES`: ``"hull"``, the area centroid of their ground
            projection's convex hull (unbiased by the side faces an oblique view
            shows), or ``"mean"``, their plain mean (the paper's Unity code).

    """

    min_pixels: int = 10
    reject_truncated: bool = True
    reject_occluded: bool = True
    occlusion_margin: float = 0.01
    centre: str = "hull"

    def __post_init__(self) -> None:
        if self.centre not in CENTRES:
            raise ValueError(f"DetectionConfig.centre must be one of {list(CENTRES)}, got {self.centre!r}")
        if isinstance(self.min_pixels, bool) or not isinstance(self.min_pixels, int) or self.min_pixels < 1:
            raise ValueError(f"min_pixels must be an integer >= 1, got {self.min_pixels!r}")
        if not (np.isfinite(self.occlusion_margin) and self.occlusion_margin >= 0):
            raise ValueError(f"occlusion_margin must be >= 0, got {self.occlusion_margin!r}")


@dataclass(frozen=True)
class Detection:
    """Per-landmark result of :func:`detect_landmarks` (arrays of length n).

    Attributes:
        detected: Whether the landmark counts as measured, bool (n,).
        centres: Planar centres (n, 2), metres; zeros where not detected (never NaN).
        pixels: Pixel count of each landmark's mask, (n,).
        truncated: Mask touches the image border, bool (n,).
        occluded: Partly hidden by a nearer landmark, bool (n,).

    """

    detected: np.ndarray
    centres: np.ndarray
    pixels: np.ndarray
    truncated: np.ndarray
    occluded: np.ndarray


_EPS = float(np.finfo(float).eps)


def hull_vertices(xy: np.ndarray) -> np.ndarray:
    """``scipy.spatial.ConvexHull(xy).vertices`` of planar points (k, 2): hull vertex indices, counter-clockwise.

    The same Qhull run (ConvexHull's options, through SciPy's own wrapper) without
    the simplex, neighbour and area arrays ConvexHull builds as well, which cost
    about as much as the hull of a landmark's few hundred points; where that
    wrapper is not importable, ConvexHull itself.

    Raises:
        QhullError: For degenerate input, as ConvexHull.

    """
    if _Qhull is None:
        return ConvexHull(xy).vertices
    qhull = _Qhull(b"i", np.ascontiguousarray(xy, dtype=np.double), b"", required_options=b"Qt")
    try:
        qhull.triangulate()
        return qhull.get_extremes_2d()
    finally:
        qhull.close()


def planar_centre(xy: np.ndarray) -> np.ndarray:
    """Area centroid of the convex hull of planar points (k, 2) -> (2,).

    Falls back to the mean for fewer than three points or collinear points.

    Raises:
        ValueError: For an empty or non-finite input.

    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0 or not np.all(np.isfinite(xy)):
        raise ValueError("planar_centre needs at least one finite point")
    if len(xy) < 3:
        return xy.mean(axis=0)
    try:
        vertices = hull_vertices(xy)
    except QhullError:
        return xy.mean(axis=0)
    poly = xy[vertices]
    # Shoelace centroid of the hull polygon, relative to its first vertex for precision.
    rel = poly - poly[0]
    nxt = np.empty_like(rel)  # rel rolled by one vertex
    nxt[:-1], nxt[-1] = rel[1:], rel[0]
    cross = rel[:, 0] * nxt[:, 1] - nxt[:, 0] * rel[:, 1]
    area = cross.sum() / 2.0
    if abs(area) <= _EPS * max(1.0, float(np.abs(rel).max()) ** 2):
        return xy.mean(axis=0)
    centre = ((rel + nxt) * cross[:, None]).sum(axis=0) / (6.0 * area)
    return centre + poly[0]


_HULL_MEMO_SIZE = 8
"""Point sets whose hull centres :func:`_hull_centre` remembers (a frame's landmarks, a few times over)."""
_hull_memo: dict[bytes, np.ndarray] = {}


def _hull_centre(xy: np.ndarray) -> np.ndarray:
    """:func:`planar_centre` of planar points (k, 2), remembered for the last few point sets.

    A truncated landmark's centre is asked for twice a frame, by
    :func:`detect_landmarks` and then by :func:`footprint_centre`, from the same
    back-projected points. The key is the points' bytes, so a centre is reused
    only for bit-identical input, of which the hull and its centroid are a
    deterministic function.
    """
    xy = np.ascontiguousarray(xy, dtype=float).reshape(-1, 2)
    key = xy.tobytes()
    centre = _hull_memo.get(key)
    if centre is None:
        centre = planar_centre(xy)
        if len(_hull_memo) >= _HULL_MEMO_SIZE:
            del _hull_memo[next(iter(_hull_memo))]  # the oldest (dicts keep insertion order)
        _hull_memo[key] = centre
    return centre.copy()


def border_ids(seg: np.ndarray) -> np.ndarray:
    """Segmentation ids present on the image border (background excluded)."""
    edge = np.concatenate([seg[0], seg[-1], seg[:, 0], seg[:, -1]])
    return np.unique(edge[edge != BACKGROUND])


def occluded_ids(seg: np.ndarray, depth: np.ndarray, margin: float) -> np.ndarray:
    """Ids of landmarks with a neighbouring pixel of another landmark nearer the camera."""
    return np.unique(np.concatenate(_occluded_pixels(seg, depth, margin)))


def _occluded_pixels(seg: np.ndarray, depth: np.ndarray, margin: float) -> list[np.ndarray]:
    """The ids of the pixels that a 4-neighbour of another landmark, nearer the camera, hides in part.

    Each pair of neighbours along a row or a column is compared once for both
    of its pixels: the pair's two labels must be distinct landmarks, and the
    farther pixel of the pair is hit.
    """
    hits = []
    for first, second in _NEIGHBOUR_PAIRS:
        a, b, da, db = seg[first], seg[second], depth[first], depth[second]
        pair = (a != BACKGROUND) & (b != BACKGROUND) & (a != b)
        hits.append(b[pair & (da < db - margin)])
        hits.append(a[pair & (db < da - margin)])
    return hits


def _flags(ids: np.ndarray, n: int) -> np.ndarray:
    """Which of the ids 0 … n − 1 occur in ``ids`` (all in that range), bool (n,)."""
    return np.bincount(ids, minlength=n) > 0


def detect_landmarks(
    depth: np.ndarray,
    seg: np.ndarray,
    intr: Intrinsics,
    pose: CameraPose,
    n_landmarks: int,
    config: DetectionConfig | None = None,
) -> Detection:
    """Detect landmarks and measure their planar centres.

    Args:
        depth: Depth image (H, W), metres (camera-frame z).
        seg: Landmark id of each pixel (H, W), ints in [−1, n); −1 is background.
        intr: Intrinsics of the image.
        pose: Camera pose when the image was taken.
        n_landmarks: Number of landmarks n (ids 0 … n − 1).
        config: Detection settings (default :class:`DetectionConfig`).

    Returns:
        The :class:`Detection`.

    Raises:
        ValueError: For mismatched image shapes or ids outside [−1, n).

    """
    config = config or DetectionConfig()
    depth = np.asarray(depth)
    seg = np.asarray(seg)
    if depth.shape != seg.shape or depth.shape != (intr.height, intr.width):
        raise ValueError(
            f"depth {depth.shape} and segmentation {seg.shape} must both be {(intr.height, intr.width)} (H, W)"
        )
    if seg.size and (seg.min() < BACKGROUND or seg.max() >= n_landmarks):
        raise ValueError(f"segmentation ids must be in [-1, {n_landmarks}), got [{seg.min()}, {seg.max()}]")
    n = n_landmarks
    fg = seg != BACKGROUND
    edge = np.concatenate([seg[0], seg[-1], seg[:, 0], seg[:, -1]])
    truncated = _flags(edge[edge != BACKGROUND], n)
    if not fg.any():
        zeros = np.zeros(n, dtype=bool)
        return Detection(zeros, np.zeros((n, 2)), np.zeros(n, dtype=np.int64), truncated, zeros.copy())
    # Every landmark pixel, and so every occlusion edge (it joins two of them), lies in their bounding box.
    rows, cols = np.flatnonzero(fg.any(axis=1)), np.flatnonzero(fg.any(axis=0))
    top, left = int(rows[0]), int(cols[0])
    box = (slice(top, int(rows[-1]) + 1), slice(left, int(cols[-1]) + 1))
    seg, depth, fg = seg[box], depth[box], fg[box]
    pixels = np.bincount(seg[fg], minlength=n)[:n]
    if np.count_nonzero(pixels) > 1:
        occluded = _flags(np.concatenate(_occluded_pixels(seg, depth, config.occlusion_margin)), n)
    else:  # an occlusion edge joins two distinct landmarks: with one in view there is none
        occluded = np.zeros(n, dtype=bool)
    detected = pixels >= config.min_pixels
    if config.reject_truncated:
        detected &= ~truncated
    if config.reject_occluded:
        detected &= ~occluded
    centres = np.zeros((n, 2))
    if detected.any():
        # Row-major order inside the box is the image's, so the points come in the same order.
        rows, cols = np.nonzero(fg & np.isfinite(depth) & (depth > 0))
        ids = seg[rows, cols]
        points = backproject_pixels(rows + top, cols + left, depth[rows, cols], intr, pose)
        for j in np.flatnonzero(detected):
            mine = ids == j
            if mine.sum() < config.min_pixels:
                detected[j] = False
                continue
            xy = points[mine, :2]
            centres[j] = _hull_centre(xy) if config.centre == "hull" else xy.mean(axis=0)
    return Detection(detected, centres, pixels, truncated, occluded)


def inward_normals(seg_ids_on_sides: dict[str, bool], pose: CameraPose) -> list[np.ndarray]:
    """Ground-plane unit vectors pointing from each touched image border into the image.

    Args:
        seg_ids_on_sides: Which borders the mask touches, keys ``left``, ``right``,
            ``top``, ``bottom`` (image columns 0 / W−1, rows 0 / H−1).
        pose: The camera pose (OpenCV axes: image right = camera x, image down = camera y).

    """
    x, y = pose.rotation[:2, 0], pose.rotation[:2, 1]
    signs = {"left": x, "right": -x, "top": y, "bottom": -y}
    out = []
    for side, touched in seg_ids_on_sides.items():
        v = signs[side]
        flat = v.ravel(order="K")  # np.linalg.norm's contiguous copy, dot product and square root, without its wrapper
        norm = math.sqrt(flat.dot(flat))
        if touched and norm > 1e-9:
            out.append(v / norm)
    return out


def footprint_centre(xy: np.ndarray, normals: Sequence[np.ndarray], reach: float) -> np.ndarray:
    """Centre of a landmark cut by the image border, from its visible outline and known reach.

    The visible part keeps the object's far side (the one facing the image
    centre), so along each inward normal n the centre lies ``reach`` behind the
    farthest visible point: c·n = max(p·n) − reach. Along the border the hull
    centroid of the visible part stays (a footprint cut by a line is symmetric
    about the cut's perpendicular through its centre). docs/METHOD.md §7.

    Args:
        xy: Visible ground points (k, 2).
        normals: Inward unit normals (one per touched border, orthogonal for a corner).
        reach: The object's mean extent from its centre, metres.

    """
    centre = _hull_centre(xy)
    for n in normals:
        centre = centre + ((xy @ n).max() - reach - centre @ n) * n
    return centre


def touched_sides(seg: np.ndarray, landmark: int) -> dict[str, bool]:
    """Which image borders landmark ``landmark``'s mask touches."""
    return {
        "left": bool((seg[:, 0] == landmark).any()),
        "right": bool((seg[:, -1] == landmark).any()),
        "top": bool((seg[0] == landmark).any()),
        "bottom": bool((seg[-1] == landmark).any()),
    }


def recentre_truncated(
    det: Detection,
    depth: np.ndarray,
    seg: np.ndarray,
    intr: Intrinsics,
    pose: CameraPose,
    reach: np.ndarray,
) -> Detection:
    """Replace the hull centres of detected, truncated landmarks by :func:`footprint_centre`.

    Args:
        det: Detection made with ``reject_truncated=False``.
        depth: Depth image the detection used (H, W).
        seg: Labels it used (H, W).
        intr: Intrinsics.
        pose: The (estimated) camera pose it used.
        reach: Mean footprint extent of each landmark's object (n,), metres.

    """
    todo = np.flatnonzero(det.detected & det.truncated)
    if len(todo) == 0:
        return det
    centres = det.centres.copy()
    valid = np.isfinite(depth) & (depth > 0)
    for j in todo:
        rows, cols = np.nonzero((seg == j) & valid)
        xy = backproject_pixels(rows, cols, depth[rows, cols], intr, pose)[:, :2]
        normals = inward_normals(touched_sides(seg, j), pose)
        if len(xy):
            centres[j] = footprint_centre(xy, normals, float(reach[j]))
    return Detection(det.detected, centres, det.pixels, det.truncated, det.occluded)
