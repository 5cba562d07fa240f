"""Data association without ground-truth ids: a landmark-and-bias tracker gated by joint compatibility.

The drone's navigation error is a slowly varying bias b (perception/pose.py: a
Gauss–Markov process with a correlation time of a minute for standard GNSS)
that moves every back-projected point of a view by about the same amount. Blobs
assigned one by one to the nearest predicted landmark then swap landmarks
whenever b is comparable with their spacing, and each wrong measurement pulls
the estimate towards the next wrong one. Two standard remedies, both here:

1. :class:`BiasTracker`: the detector's own linear Kalman filter over the
   planar landmark positions and b, z = x_j + b + w, so the correlation that b
   puts between landmarks is kept and b itself is learned from the landmarks
   already seen (a SLAM front end's map and pose bias). Both axes share one
   covariance matrix (isotropic priors and noise), so the state is a mean
   (n + 1, 2) and a covariance (n + 1, n + 1).
2. :func:`associate`: every assignment whose innovations are jointly
   consistent with the predicted covariance (the joint compatibility test of
   Neira & Tardós, IEEE T-RA 2001: a χ² gate of 2p degrees of freedom for p
   pairs) is weighted by its likelihood, as in joint probabilistic data
   association, and a blob is given to a landmark only where that pair's
   probability is high; an ambiguous blob is left unmeasured.

A scene may declare objects that are no landmarks but look like them (its
distractors, :class:`Lookalikes`): they add their known density, at their own
colours, to the clutter term a blob left unexplained is weighed with, so a blob
of a landmark's colour where a copy of that landmark may stand is less surely
that landmark.

The tracker only decides which blob is which landmark. The task's own filter
(the paper's, :mod:`sim.information`) is not touched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.stats import chi2


@dataclass(frozen=True)
class AssociationConfig:
    """Settings of the association.

    Attributes:
        centroid_std: σ of a blob centroid's ground point about the landmark's
            centre, metres per axis (an object's top seen obliquely, a part of it
            cut or occluded).
        individual_probability: Gate of one pair (χ² with 2 degrees of freedom).
        joint_probability: Gate of a whole assignment (χ² with 2p degrees of freedom).
        chroma_std: σ of a blob's mean chromaticity about its object's expected
            one, per component (shading, camera noise, the ground at its border).
        chroma_area: Area of the chromaticity triangle a blob that is no landmark
            may show (r, g >= 0, r + g <= 1: 0.5), uniformly.
        clutter_density: Expected blobs per m² of ground that are no landmark
            (merged or split objects, ground texture), 1/m²: the likelihood of
            leaving a blob unexplained.
        min_probability: Smallest probability of a pair that is measured.
        max_blobs: Blobs considered per image, the largest first (bounds the search).
        max_hypotheses: Assignments weighed per image at most (bounds the search).

    """

    centroid_std: float = 0.2
    individual_probability: float = 0.99
    joint_probability: float = 0.99
    chroma_std: float = 0.04
    chroma_area: float = 0.5
    clutter_density: float = 0.01
    min_probability: float = 0.9
    max_blobs: int = 8
    max_hypotheses: int = 20000

    def __post_init__(self) -> None:
        if not (math.isfinite(self.centroid_std) and self.centroid_std > 0):
            raise ValueError(f"AssociationConfig.centroid_std must be a finite number > 0, got {self.centroid_std!r}")
        for name in ("clutter_density", "chroma_std", "chroma_area"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"AssociationConfig.{name} must be a finite number > 0, got {value!r}")
        for name in ("individual_probability", "joint_probability", "min_probability"):
            value = getattr(self, name)
            if not (0.0 < value < 1.0):
                raise ValueError(f"AssociationConfig.{name} must be in (0, 1), got {value!r}")
        for name in ("max_blobs", "max_hypotheses"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"AssociationConfig.{name} must be an integer >= 1, got {value!r}")


class Lookalikes(NamedTuple):
    """Objects a scene declares that are no landmarks but show in the image as blobs (its distractors).

    Attributes:
        density: How many of each kind stand per m² of the area they are drawn
            in (k,), 1/m².
        chroma: The chromaticity (r, g) each kind is expected to show (k, 2), or
            None where the detector is not told (then each counts at any colour).

    """

    density: np.ndarray
    chroma: np.ndarray | None = None


def clutter_log_excess(
    config: AssociationConfig, lookalikes: Lookalikes, m: int, blob_chroma: np.ndarray | None
) -> np.ndarray:
    """log(λᵢ / ``clutter_density``) of each of m blobs: what the look-alikes add to its clutter density λᵢ.

    A blob that is no landmark has the density ``clutter_density`` at a colour
    uniform over ``chroma_area``, plus each look-alike kind's density at that
    kind's colour (a Gaussian of σ ``chroma_std``). Relative to the uniform
    colour the pair terms are weighed against,
    λᵢ = clutter_density + Σ_k density_k · chroma_area · N(cᵢ; c_k, σ² I).
    """
    density = np.asarray(lookalikes.density, dtype=float).reshape(-1)
    if blob_chroma is None or lookalikes.chroma is None:
        extra = np.full(m, float(density.sum()))
    else:
        dc = np.asarray(blob_chroma, dtype=float)[:, None, :] - np.asarray(lookalikes.chroma, dtype=float)[None]
        c2 = np.sum(dc**2, axis=2) / config.chroma_std**2
        colour = np.exp(-0.5 * c2) * config.chroma_area / (2.0 * math.pi * config.chroma_std**2)
        extra = colour @ density
    return np.log1p(extra / config.clutter_density)


class Silhouettes(NamedTuple):
    """The most pixels each landmark's object can fill in the downward camera's image.

    A view of one object fills at most its silhouette; a blob larger than that is
    two touching objects merged into one (their centre lies between them), which
    :func:`perception.rgb_detector.detect_rgb` leaves unmeasured.

    Attributes:
        radii: Planar distances of the object from the camera's nadir (k,), metres, increasing.
        pixels: The largest silhouette over the object's headings at each distance (n, k), pixels.

    """

    radii: np.ndarray
    pixels: np.ndarray

    def at(self, ids: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """The bound of landmarks ``ids`` (m,) at planar distances ``radius`` (m,), interpolated, held past the ends."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        radius = np.asarray(radius, dtype=float).reshape(-1)
        pairs = zip(ids.tolist(), radius.tolist(), strict=True)
        return np.array([np.interp(r, self.radii, self.pixels[j]) for j, r in pairs], dtype=float)


class LandmarkPrediction(NamedTuple):
    """Where each landmark's ground point is expected in the estimated world frame.

    Attributes:
        mean: Predicted planar points (n, 2), metres.
        cov: Their covariance per axis (n, n), m² (both axes alike); the
            off-diagonal is what a shared navigation bias puts between landmarks.
        chroma: The chromaticity (r, g) = (R, G) / (R + G + B) each landmark's
            object is expected to show in the image (n, 2), or None where the
            detector is not told what the landmarks look like.
        lookalikes: The scene's objects that are no landmarks but look like
            blobs (:class:`Lookalikes`), or None where it declares none.
        silhouettes: How many pixels each landmark's object can fill
            (:class:`Silhouettes`), or None where the detector is not told their sizes.

    """

    mean: np.ndarray
    cov: np.ndarray
    chroma: np.ndarray | None = None
    lookalikes: Lookalikes | None = None
    silhouettes: Silhouettes | None = None

    @classmethod
    def independent(cls, means: np.ndarray, std: np.ndarray | float, bias_std: float = 0.0) -> LandmarkPrediction:
        """Estimates of independent σ each, all shifted by one unknown bias of σ ``bias_std`` per axis."""
        means = np.asarray(means, dtype=float).reshape(-1, 2)
        n = len(means)
        var = np.asarray(std, dtype=float) ** 2
        if var.size != 1 and var.shape != (n,):
            raise ValueError(f"std must be one number or one per landmark ({n}), got shape {var.shape}")
        cov = np.zeros((n, n))
        np.fill_diagonal(cov, var)
        cov += bias_std**2
        return cls(means, cov)


class BiasTracker:
    """Linear Kalman filter over the landmarks' planar positions and the navigation bias (module docstring).

    Args:
        prior_mean: Prior landmark positions (n, 2), metres.
        prior_var: Their variance per axis (n,), m².
        bias_std: Stationary σ of the horizontal bias per axis, metres.
        bias_tau: Its correlation time, seconds (``math.inf``: constant).

    """

    def __init__(self, prior_mean: np.ndarray, prior_var: np.ndarray, bias_std: float, bias_tau: float) -> None:
        prior_mean = np.asarray(prior_mean, dtype=float).reshape(-1, 2)
        n = len(prior_mean)
        self.n = n
        self.bias_std = float(bias_std)
        self.bias_tau = float(bias_tau)
        self.mean = np.zeros((n + 1, 2))
        self.mean[:n] = prior_mean
        self.cov = np.zeros((n + 1, n + 1))
        self.cov[np.arange(n), np.arange(n)] = np.broadcast_to(np.asarray(prior_var, dtype=float), (n,))
        self.cov[n, n] = self.bias_std**2

    def predict(self, duration: float) -> None:
        """Advance the bias by ``duration`` seconds (first-order Gauss–Markov); landmarks are static."""
        phi = 0.0 if self.bias_tau <= 0 else math.exp(-duration / self.bias_tau)
        n = self.n
        self.mean[n] *= phi
        self.cov[n, :] *= phi
        self.cov[:, n] *= phi
        self.cov[n, n] += (1.0 - phi**2) * self.bias_std**2

    def prediction(self) -> LandmarkPrediction:
        """The ground points z = x_j + b the next image should show, and their covariance."""
        n, p = self.n, self.cov
        cross = p[:n, n]
        cov = p[:n, :n] + cross[:, None] + cross[None, :] + p[n, n]
        return LandmarkPrediction(self.mean[:n] + self.mean[n], cov)

    def update(self, ids: np.ndarray, points: np.ndarray, var: np.ndarray | float) -> None:
        """Fuse the measured ground points of landmarks ``ids`` (k,), (k, 2), of variance ``var`` per axis."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if len(ids) == 0:
            return
        h = np.zeros((len(ids), self.n + 1))
        h[np.arange(len(ids)), ids] = 1.0
        h[:, self.n] = 1.0
        ph = self.cov @ h.T
        s = h @ ph + np.diag(np.broadcast_to(np.asarray(var, dtype=float), (len(ids),)))
        gain = np.linalg.solve(s, ph.T).T
        self.mean = self.mean + gain @ (np.asarray(points, dtype=float).reshape(-1, 2) - h @ self.mean)
        self.cov = self.cov - gain @ ph.T
        self.cov = 0.5 * (self.cov + self.cov.T)


def joint_log_likelihood(
    points: np.ndarray, point_var: np.ndarray, prediction: LandmarkPrediction, blobs: list[int], ids: list[int]
) -> tuple[float, float]:
    """Joint Mahalanobis distance (both axes) and Gaussian log-likelihood of pairing ``blobs[i]`` with ``ids[i]``."""
    js, bs = np.asarray(ids), np.asarray(blobs)
    s = prediction.cov[np.ix_(js, js)] + np.diag(point_var[bs])
    nu = points[bs] - prediction.mean[js]
    dist = float(np.sum(nu * np.linalg.solve(s, nu)))
    _, logdet = np.linalg.slogdet(s)
    return dist, -0.5 * dist - logdet - len(js) * math.log(2.0 * math.pi)


def association_probabilities(
    points: np.ndarray,
    point_var: np.ndarray | float,
    prediction: LandmarkPrediction,
    config: AssociationConfig,
    blob_chroma: np.ndarray | None = None,
) -> np.ndarray:
    """Probability that each blob is each landmark, (m, n), over every jointly compatible assignment.

    Each assignment H (a landmark per blob or none, no landmark twice) whose
    pairs pass the individual and the joint gate is weighted by its likelihood:
    the Gaussian density of its innovations under the prediction's covariance
    (the shared bias correlates them), times that of each pair's colour
    difference where both colours are known (against a uniform colour for a
    blob that is no landmark), times ``clutter_density`` for each blob it leaves
    unexplained (more where the prediction declares look-alikes of the blob's
    colour, :func:`clutter_log_excess`). A pair's probability is the weight of the assignments
    that hold it over the weight of all.

    Args:
        points: Blob ground points (m, 2), metres, in the estimated world frame (NaN: unusable).
        point_var: Their own variance per axis (m,) or one for all, m².
        prediction: The landmarks' predicted points and covariance.
        config: Gates and clutter density.
        blob_chroma: Each blob's mean chromaticity (m, 2), or None.

    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    m, n = len(points), len(prediction.mean)
    prob = np.zeros((m, n))
    if m == 0 or n == 0:
        return prob
    var = np.broadcast_to(np.asarray(point_var, dtype=float), (m,)).astype(float)
    nu = points[:, None, :] - prediction.mean[None, :, :]
    d2 = np.sum(nu**2, axis=2) / (np.diag(prediction.cov)[None, :] + var[:, None])
    allowed = np.isfinite(d2) & (d2 <= chi2.ppf(config.individual_probability, 2))
    colour = np.zeros((m, n))  # log-likelihood ratio of each pair's colour against clutter's
    if blob_chroma is not None and prediction.chroma is not None:
        dc = np.asarray(blob_chroma, dtype=float)[:, None, :] - np.asarray(prediction.chroma, dtype=float)[None]
        c2 = np.sum(dc**2, axis=2) / config.chroma_std**2
        allowed &= c2 <= chi2.ppf(config.individual_probability, 2)
        colour = -0.5 * c2 - math.log(2.0 * math.pi * config.chroma_std**2) + math.log(config.chroma_area)
    candidates = [list(np.flatnonzero(allowed[i])) for i in range(m)]
    gates = chi2.ppf(config.joint_probability, 2 * np.arange(1, m + 1))
    log_clutter = math.log(config.clutter_density)
    excess = None
    if prediction.lookalikes is not None:
        excess = clutter_log_excess(config, prediction.lookalikes, m, blob_chroma)
    found: list[tuple[float, list[tuple[int, int]]]] = []

    def search(i: int, pairs: list[tuple[int, int]], log_l: float) -> None:
        if len(found) >= config.max_hypotheses:
            return
        if i == m:
            log_l += (m - len(pairs)) * log_clutter
            if excess is not None:
                explained = {b for b, _ in pairs}
                log_l += sum(float(excess[b]) for b in range(m) if b not in explained)
            found.append((log_l, pairs))
            return
        search(i + 1, pairs, log_l)
        used = {j for _, j in pairs}
        for j in candidates[i]:
            if j in used:
                continue
            trial = [*pairs, (i, j)]
            dist, log_trial = joint_log_likelihood(
                points, var, prediction, [b for b, _ in trial], [k for _, k in trial]
            )
            if dist <= gates[len(trial) - 1]:
                search(i + 1, trial, log_trial + sum(colour[b, k] for b, k in trial))

    search(0, [], 0.0)
    logs = np.array([h[0] for h in found])
    weights = np.exp(logs - logs.max())
    weights /= weights.sum()
    for w, pairs in zip(weights, (h[1] for h in found), strict=True):
        for i, j in pairs:
            prob[i, j] += w
    return prob


def associate(
    points: np.ndarray,
    point_var: np.ndarray | float,
    prediction: LandmarkPrediction,
    config: AssociationConfig,
    blob_chroma: np.ndarray | None = None,
) -> np.ndarray:
    """Landmark id of each blob (−1: none): its most probable landmark where that is at least ``min_probability``.

    A blob that could as well be another landmark is left out rather than
    guessed: a missed measurement costs a little information, a wrong one biases
    the estimate it joins (and, through the tracker, the next association).
    """
    prob = association_probabilities(points, point_var, prediction, config, blob_chroma)
    out = np.full(len(prob), -1, dtype=np.int64)
    if prob.size == 0:
        return out
    best = prob.argmax(axis=1)
    sure = prob[np.arange(len(prob)), best] >= config.min_probability
    out[sure] = best[sure]
    return out
