"""Segmentation errors: ground-truth masks with imperfect boundaries.

A learned segmenter's masks are right in the interior and wrong along the
outline: the whole outline may sit a pixel or two inside or outside the object
(a bias of the model at that scale), and single boundary pixels flip. Both are
modelled on the renderer's ground-truth labels:

- each landmark's mask is eroded or dilated by a random whole number of pixels
  in ``[-max_shift_px, max_shift_px]`` (OpenCV morphology with a 3×3 cross,
  drawn per landmark per image); dilation only claims background pixels;
- each remaining boundary pixel (one with a 4-neighbour of another label)
  takes that neighbour's label with probability ``flip_probability``.

Pixels farther than ``max_shift_px + 1`` from every label boundary never change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from perception.detection import BACKGROUND

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


@dataclass(frozen=True)
class BoundaryErrorConfig:
    """Boundary errors of the segmentation.

    No datasheet exists for a segmenter, so the defaults are a modelling
    choice: mask errors concentrate in a band a few pixels wide along the
    outline (the reason boundary metrics such as Boundary IoU, Cheng et al.,
    CVPR 2021, score only that band); 1 px of shift and 20% flips stand for a
    good segmenter on compact, high-contrast objects at this resolution.

    Attributes:
        max_shift_px: Largest erosion/dilation of a landmark's outline, pixels.
        flip_probability: Chance that a boundary pixel takes its neighbour's label.

    """

    max_shift_px: int = 1
    flip_probability: float = 0.2

    def __post_init__(self) -> None:
        if isinstance(self.max_shift_px, bool) or not isinstance(self.max_shift_px, int) or self.max_shift_px < 0:
            raise ValueError(f"BoundaryErrorConfig.max_shift_px must be an integer >= 0, got {self.max_shift_px!r}")
        p = self.flip_probability
        if isinstance(p, bool) or not isinstance(p, int | float) or not (math.isfinite(p) and 0.0 <= p <= 1.0):
            raise ValueError(f"BoundaryErrorConfig.flip_probability must be in [0, 1], got {p!r}")

    @property
    def enabled(self) -> bool:
        """Whether any error is applied."""
        return self.max_shift_px > 0 or self.flip_probability > 0


NO_BOUNDARY_ERRORS = BoundaryErrorConfig(max_shift_px=0, flip_probability=0.0)
"""Ground-truth segmentation."""


def boundary_mask(labels: np.ndarray) -> np.ndarray:
    """Pixels with a 4-neighbour of a different label, bool (H, W)."""
    labels = np.asarray(labels)
    edge = np.zeros(labels.shape, dtype=bool)
    diff_r = labels[1:, :] != labels[:-1, :]
    diff_c = labels[:, 1:] != labels[:, :-1]
    edge[1:, :] |= diff_r
    edge[:-1, :] |= diff_r
    edge[:, 1:] |= diff_c
    edge[:, :-1] |= diff_c
    return edge


def perturb_boundaries(labels: np.ndarray, config: BoundaryErrorConfig, rng: np.random.Generator) -> np.ndarray:
    """Segmentation with boundary errors.

    Args:
        labels: Ground-truth labels (H, W), ints; :data:`BACKGROUND` for no landmark.
        config: The error model.
        rng: The random generator (one integer per landmark present, one
            uniform and one choice per boundary pixel).

    Returns:
        New labels (H, W), same dtype.

    """
    labels = np.asarray(labels)
    if not config.enabled:
        return labels.copy()
    out = labels.copy()
    fg = labels != BACKGROUND
    if not fg.any():
        # No outline to shift and no boundary pixel to flip; the draws stay as they were (none).
        if config.max_shift_px > 0:
            rng.integers(-config.max_shift_px, config.max_shift_px + 1, 0)
        if config.flip_probability > 0:
            rng.random(0)
        return out
    # Every change lies within max_shift_px + 1 pixels of a landmark pixel: work on that window only
    # (row-major order inside it is the image's, so the draws fall on the same pixels).
    window = _window(fg, config.max_shift_px + 1)
    if config.max_shift_px > 0:
        _shift_outlines(labels[window], out[window], config.max_shift_px, rng)
    if config.flip_probability > 0:
        rows, cols = np.nonzero(boundary_mask(out[window]))
        rows, cols = rows + window[0].start, cols + window[1].start
        flip = rng.random(len(rows)) < config.flip_probability
        rows, cols = rows[flip], cols[flip]
        if len(rows):
            # Each flipping pixel copies one of its 4-neighbours (chosen at random) from the pre-flip labels.
            offsets = _FLIP_OFFSETS[rng.integers(0, 4, len(rows))]
            # Clipped to the image (np.clip's wrapper costs more than its two integer comparisons).
            nr = np.minimum(np.maximum(rows + offsets[:, 0], 0), labels.shape[0] - 1)
            nc = np.minimum(np.maximum(cols + offsets[:, 1], 0), labels.shape[1] - 1)
            out[rows, cols] = out[nr, nc]
    return out


_FLIP_OFFSETS = np.array([(0, 1), (0, -1), (1, 0), (-1, 0)])
"""The 4-neighbour a flipping boundary pixel copies, by the index drawn for it."""


def _window(fg: np.ndarray, margin: int) -> tuple[slice, slice]:
    """The bounding box of ``fg`` grown by ``margin`` pixels, clipped to the image."""
    rows, cols = np.flatnonzero(fg.any(axis=1)), np.flatnonzero(fg.any(axis=0))
    h, w = fg.shape
    return (
        slice(max(int(rows[0]) - margin, 0), min(int(rows[-1]) + margin + 1, h)),
        slice(max(int(cols[0]) - margin, 0), min(int(cols[-1]) + margin + 1, w)),
    )


def _shift_outlines(labels: np.ndarray, out: np.ndarray, max_shift: int, rng: np.random.Generator) -> None:
    """Erode or dilate each landmark's mask in ``labels`` by a random whole number of pixels, into ``out``."""
    counts = np.bincount((labels[labels != BACKGROUND]).ravel())  # ids present (faster than np.unique)
    ids = np.nonzero(counts)[0]
    shifts = rng.integers(-max_shift, max_shift + 1, len(ids))
    grown = []
    for j, shift in zip(ids, shifts, strict=True):
        if shift == 0:
            continue
        own = labels == j
        mask = own.view(np.uint8)
        if shift < 0:
            out[own & ~cv2.erode(mask, _CROSS, iterations=int(-shift)).view(bool)] = BACKGROUND
        else:
            grown.append((j, cv2.dilate(mask, _CROSS, iterations=int(shift)).view(bool)))
    free = (labels == BACKGROUND) & (out == BACKGROUND)
    for j, mask in grown:  # dilation claims background only (never another landmark's pixels)
        claimed = mask & free
        out[claimed] = j
        free &= ~claimed


def mask_invalid_depth(labels: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Labels with pixels of invalid depth set to background (they cannot be back-projected)."""
    out = np.array(labels, copy=True)
    out[~np.asarray(valid, dtype=bool)] = BACKGROUND
    return out
