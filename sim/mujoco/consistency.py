"""Filter consistency of the MuJoCo sensor: an evaluation posterior per landmark and its NEES.

The policy's state (Y, μ) is the paper's and is not touched. Beside it, for
evaluation only, :class:`ConsistencyFilter` keeps a Kalman posterior of each
landmark's planar centre that uses the calibrated V of every detection
(docs/METHOD.md §7, "Filter consistency (NEES)"). The drone's navigation error
is not white: it is a sum of slowly varying Gauss–Markov biases that every
detection of consecutive steps shares (perception/pose.py). Averaging them like
white noise would make the posterior overconfident, so each landmark's state is
augmented with those biases (a Schmidt-style augmented state; their statistics
are known, not estimated from the data):

    z = x + b_pos + b_tilt + ψ · (−r_y, r_x) + s + w,    w ~ N(0, V_white I₂),

with b_pos the horizontal position error, b_tilt the roll/pitch error levered
over the altitude (for a gimbal, its pointing residual), ψ the heading error(s)
turning the point about the camera at planar offset r, and every bias a
first-order Gauss–Markov process advanced by the step's flight time, and s the
landmark's shape bias: the part of the image error that its own detections from
nearby viewpoints share (the hull misses the same overhang each time), constant
over the episode, with a variance calibrated per library object. The
per-landmark marginal of the shared biases is exact, so the posterior is
consistent without modelling cross-landmark correlations. Measurements whose
innovation fails a χ²₂ gate at 99.9 % (a wrong association of the RGB detector)
are not used, as a field filter would.

:func:`nees` and :func:`nees_interval` give the test of §7.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

try:  # NumPy's LAPACK gufuncs, under np.linalg.solve and np.linalg.inv (_solve, _inv)
    from numpy.linalg import _umath_linalg
except ImportError:  # pragma: no cover - another NumPy layout: the public functions do the same
    _umath_linalg = None

GATE_PROBABILITY = 0.999
"""Innovation gate of the evaluation filter (χ² with 2 degrees of freedom)."""
GATE = float(chi2.ppf(GATE_PROBABILITY, 2))
"""The gate's threshold on the innovation's squared Mahalanobis length (computed once: SciPy's ppf is slow)."""


@dataclass(frozen=True)
class BiasComponent:
    """One slowly varying error shared by consecutive detections.

    Attributes:
        kind: ``"planar"`` (a 2-D shift of the ground point, two states) or
            ``"yaw"`` (a heading error, one state, shift ψ·(−r_y, r_x)).
        std: Stationary σ: metres for ``planar``, radians for ``yaw``.
        tau: Correlation time, seconds (``math.inf``: constant over an episode).

    """

    kind: str
    std: float
    tau: float

    @property
    def size(self) -> int:
        """States of the component."""
        return 2 if self.kind == "planar" else 1


def bias_components(fidelity, altitude: float, navigation: bool = True) -> list[BiasComponent]:
    """The slowly varying biases of a :class:`~sim.mujoco.fidelity.FidelityConfig`.

    Position error (σ_h, τ_pos); for a rigid camera the estimator's roll/pitch
    error over the altitude and its heading error; for a gimbal its pointing
    residual (roll/pitch over the altitude, and yaw) and the estimator's heading
    error (the gimbal levels itself, so the estimator's roll/pitch do not enter;
    perception.pose.estimated_camera_pose).

    Args:
        fidelity: The preset.
        altitude: Camera height, metres.
        navigation: Include the navigation errors. Without them only the gimbal's
            pointing residual is left: the biases of a posterior that is told the
            navigation error (the image posterior of docs/METHOD.md §7).

    """
    pose, mount = fidelity.pose, fidelity.mount
    out = []
    if navigation and pose.horizontal_std > 0:
        out.append(BiasComponent("planar", pose.horizontal_std, pose.position_tau))
    if mount.mount == "rigid":
        if navigation and pose.tilt_std > 0:
            out.append(BiasComponent("planar", altitude * math.radians(pose.tilt_std), pose.attitude_tau))
    elif mount.residual_std > 0:
        res = math.radians(mount.residual_std)
        out.append(BiasComponent("planar", altitude * res, mount.residual_tau))
        out.append(BiasComponent("yaw", res, mount.residual_tau))
    if navigation and pose.yaw_std > 0:
        out.append(BiasComponent("yaw", math.radians(pose.yaw_std), pose.attitude_tau))
    return out


class ConsistencyFilter:
    """Augmented-state Kalman posterior of every landmark's planar centre (evaluation only)."""

    def __init__(self, components: list[BiasComponent]) -> None:
        """Set the bias model (see :func:`bias_components`)."""
        for c in components:
            if c.kind not in ("planar", "yaw") or not (c.std >= 0 and c.tau > 0):
                raise ValueError(f"bad bias component {c!r}")
        # The last two states are the landmark's own shape bias (constant, variance per landmark at reset).
        self.components = [*components, BiasComponent("planar", 0.0, math.inf)]
        self.dim = 2 + sum(c.size for c in self.components)
        # The measurement matrix: identity on the centre and every planar bias; yaw columns get the lever per detection.
        self._h = np.zeros((2, self.dim))
        self._h[:, :2] = np.eye(2)
        self._yaw_columns: list[int] = []
        k = 2
        for c in self.components:
            if c.kind == "planar":
                self._h[:, k : k + 2] = np.eye(2)
            else:
                self._yaw_columns.append(k)
            k += c.size
        self._eye2, self._eye = np.eye(2), np.eye(self.dim)
        self._transition: tuple | None = None
        self.mean: np.ndarray | None = None
        self.cov: np.ndarray | None = None
        self.measured: np.ndarray | None = None
        self.rejected = 0

    def reset(self, mean: np.ndarray, variance: float, shape_variance: np.ndarray | float = 0.0) -> None:
        """Start from the episode's initial estimates μ₀ (n, 2) with per-axis prior ``variance``.

        ``shape_variance`` (n,) or scalar: per-axis variance of each landmark's
        shape bias, the part of the image error its detections share.
        """
        mean = np.asarray(mean, dtype=float)
        n = len(mean)
        self.mean = np.zeros((n, self.dim))
        self.mean[:, :2] = mean
        # Block-diagonal with diagonal blocks: the centre's prior, then each bias's stationary variance.
        cov = np.diag([variance, variance] + [c.std**2 for c in self.components for _ in range(c.size)])
        self.cov = np.repeat(cov[None], n, axis=0)
        shape = np.broadcast_to(np.asarray(shape_variance, dtype=float), (n,))
        self.cov[:, -2, -2] = shape
        self.cov[:, -1, -1] = shape
        self.measured = np.zeros(n, dtype=bool)
        self.rejected = 0

    def predict(self, dt: float) -> None:
        """Advance the biases by ``dt`` seconds (exact Gauss–Markov discretization)."""
        if self._transition is None or self._transition[0] != dt:  # most steps fly the nominal duration
            # Built as Python lists: a handful of entries, where NumPy slice assignments cost more than the arithmetic.
            phi, q = [1.0, 1.0], [0.0, 0.0]
            for c in self.components:
                f = math.exp(-dt / c.tau) if dt > 0 and math.isfinite(c.tau) else 1.0
                phi += [f] * c.size
                q += [c.std**2 * (1.0 - f * f)] * c.size
            phi = np.array(phi)
            self._transition = (dt, phi, phi[None, :, None], phi[None, None, :], np.diag(q))
        _, phi, rows, cols, noise = self._transition
        self.mean *= phi
        # In place (update writes its rows in place too): the products and sum of cov * rows * cols + noise.
        cov = self.cov
        cov *= rows
        cov *= cols
        cov += noise

    def update(self, measured: np.ndarray, z: np.ndarray, white_var: np.ndarray, camera_xy: np.ndarray) -> None:
        """Fuse the detections of one step.

        Args:
            measured: Which landmarks were detected, bool (n,).
            z: Their planar centres (n, 2).
            white_var: Per-axis V of the image part of each detection (n,), m²
                (the pose biases are in the state, not in V).
            camera_xy: The camera's estimated planar position (2,) (for the yaw lever).

        """
        camera = np.asarray(camera_xy, dtype=float)
        eye2, eye = self._eye2, self._eye
        for j in np.flatnonzero(measured).tolist():
            h = self._h.copy()
            zj = np.asarray(z[j], dtype=float)
            rx, ry = (zj - camera).tolist()
            for k in self._yaw_columns:
                h[0, k], h[1, k] = -ry, rx
            p = self.cov[j]
            v = eye2 * float(white_var[j])
            s = h @ p @ h.T + v
            innov = zj - h @ self.mean[j]
            if float(innov @ _solve(s, innov)) > GATE:
                self.rejected += 1
                continue
            gain = p @ h.T @ _inv(s)
            self.mean[j] = self.mean[j] + gain @ innov
            ikh = eye - gain @ h
            # Joseph form: stays symmetric positive definite however small V is.
            self.cov[j] = ikh @ p @ ikh.T + gain @ v @ gain.T
            self.measured[j] = True

    def nees(self, truth: np.ndarray) -> np.ndarray:
        """NEES of the planar centre of every landmark measured at least once, (m,)."""
        e = np.asarray(truth, dtype=float) - self.mean[:, :2]
        p = self.cov[:, :2, :2]
        values = np.einsum("ni,ni->n", e, np.linalg.solve(p, e[..., None])[..., 0])
        return values[self.measured]


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(a, b)`` of a float64 matrix (m, m) and vector (m,): the same LAPACK call, without the wrapper.

    The wrapper's checks and its error state cost more than the solve of a 2 × 2
    system; the filter's S = H P Hᵀ + V is positive definite (V > 0), so the
    singular case the wrapper raises for does not arise.
    """
    if _umath_linalg is None:
        return np.linalg.solve(a, b)
    return _umath_linalg.solve1(a, b, signature="dd->d")


def _inv(a: np.ndarray) -> np.ndarray:
    """``np.linalg.inv(a)`` of a float64 matrix (m, m): the same LAPACK call without the wrapper (:func:`_solve`)."""
    if _umath_linalg is None:
        return np.linalg.inv(a)
    return _umath_linalg.inv(a, signature="d->d")


def nees(errors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """NEES εᵀ P⁻¹ ε of 2-D errors (m, 2) with covariances (m, 2, 2)."""
    e = np.asarray(errors, dtype=float).reshape(-1, 2)
    p = np.asarray(covariances, dtype=float).reshape(-1, 2, 2)
    return np.einsum("ni,ni->n", e, np.linalg.solve(p, e[..., None])[..., 0])


def nees_interval(samples: int, probability: float = 0.95, dof: int = 2) -> tuple[float, float]:
    """Two-sided interval of the mean NEES of ``samples`` independent ``dof``-D errors (docs/METHOD.md §7)."""
    if samples < 1:
        raise ValueError(f"need at least one sample, got {samples}")
    tail = (1.0 - probability) / 2.0
    k = dof * samples
    return float(chi2.ppf(tail, k) / samples), float(chi2.ppf(1.0 - tail, k) / samples)
