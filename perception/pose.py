"""The drone's own pose estimate: time-correlated position and attitude errors.

Back-projection uses the pose the drone *believes* it has, not the simulator's.
Navigation errors of GNSS receivers and GNSS/INS filters are strongly
correlated in time (multipath, atmosphere, slowly varying biases), so each
error component is a first-order Gauss–Markov process

    e_{k+1} = φ e_k + σ √(1 − φ²) w_k,    φ = exp(−Δt / τ),  w_k ~ N(0, 1),

with stationary standard deviation σ and correlation time τ. It is exact for
any step length Δt (the discretization of the continuous process), so flights
with steps of different duration keep the same statistics.

Two settings, from named hardware (:data:`RTK_POSE`, :data:`STANDARD_GNSS_POSE`);
:data:`PERFECT_POSE` is the ideal sensor.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from perception.camera import CameraPose

CEP_TO_SIGMA = 1.0 / math.sqrt(2.0 * math.log(2.0))
"""Per-axis σ of a circular Gaussian per metre of CEP (CEP = 1.1774 σ)."""


def _check_nonnegative(owner: str, name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{owner}.{name} must be a finite number >= 0, got {value!r}")


def _check_positive(owner: str, name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{owner}.{name} must be a finite number > 0, got {value!r}")


def gauss_markov_step(
    state: np.ndarray, dt: float, tau: np.ndarray | float, std: np.ndarray | float, rng: np.random.Generator
) -> np.ndarray:
    """Advance first-order Gauss–Markov processes by ``dt`` seconds (exact discretization).

    Args:
        state: Current values (...,).
        dt: Time step, seconds (>= 0; 0 returns the state unchanged).
        tau: Correlation time(s), seconds (> 0), broadcast against ``state``.
        std: Stationary standard deviation(s), broadcast against ``state``.
        rng: The random generator.

    Returns:
        The new values, same shape as ``state``.

    Raises:
        ValueError: For a negative ``dt`` or a non-positive ``tau``.

    """
    if not (math.isfinite(dt) and dt >= 0):
        raise ValueError(f"dt must be a finite number >= 0 seconds, got {dt!r}")
    tau = np.asarray(tau, dtype=float)
    if np.any(~np.isfinite(tau) | (tau <= 0)):
        raise ValueError(f"tau must be > 0 seconds, got {tau!r}")
    state = np.asarray(state, dtype=float)
    phi = np.exp(-dt / tau)
    return phi * state + np.asarray(std, dtype=float) * np.sqrt(1.0 - phi**2) * rng.standard_normal(state.shape)


def gauss_markov_sequence(
    n: int, dt: float, tau: float, std: float, rng: np.random.Generator, start: float | None = None
) -> np.ndarray:
    """``n`` samples of one stationary Gauss–Markov process at spacing ``dt`` (vectorized AR(1)).

    Args:
        n: Number of samples.
        dt: Sample spacing, seconds.
        tau: Correlation time, seconds.
        std: Stationary standard deviation.
        rng: The random generator.
        start: First value (default: drawn from the stationary distribution).

    """
    if not (math.isfinite(dt) and dt > 0 and math.isfinite(tau) and tau > 0):
        raise ValueError(f"need dt > 0 and tau > 0, got dt={dt!r}, tau={tau!r}")
    from scipy.signal import lfilter

    phi = math.exp(-dt / tau)
    w = std * math.sqrt(1.0 - phi**2) * rng.standard_normal(n)
    w[0] = std * rng.standard_normal() if start is None else start
    return lfilter([1.0], [1.0, -phi], w)


def _read_only(array: np.ndarray) -> np.ndarray:
    """``array``, made read-only (a config's cached arrays are shared by every reader)."""
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class PoseErrorConfig:
    """Stationary statistics of the navigation errors (per axis, world frame).

    Attributes:
        horizontal_std: σ of the east and north position errors, metres.
        vertical_std: σ of the height error, metres (the planar centre does not
            depend on it: back-projection along the measured depth moves the
            point along the vertical only).
        position_tau: Correlation time of the position errors, seconds.
        tilt_std: σ of the roll and pitch errors, degrees.
        yaw_std: σ of the heading error, degrees.
        attitude_tau: Correlation time of the attitude errors, seconds.

    """

    horizontal_std: float = 0.0
    vertical_std: float = 0.0
    position_tau: float = 60.0
    tilt_std: float = 0.0
    yaw_std: float = 0.0
    attitude_tau: float = 20.0

    def __post_init__(self) -> None:
        for name in ("horizontal_std", "vertical_std", "tilt_std", "yaw_std"):
            _check_nonnegative("PoseErrorConfig", name, getattr(self, name))
        for name in ("position_tau", "attitude_tau"):
            _check_positive("PoseErrorConfig", name, getattr(self, name))

    @property
    def enabled(self) -> bool:
        """Whether any error is added."""
        return any(getattr(self, n) > 0 for n in ("horizontal_std", "vertical_std", "tilt_std", "yaw_std"))

    @functools.cached_property
    def stds(self) -> np.ndarray:
        """Stationary σ of the six components (x, y, z in metres; roll, pitch, yaw in radians), read-only.

        Built once per config (every step of the twin and the MuJoCo env reads it).
        """
        t, y = math.radians(self.tilt_std), math.radians(self.yaw_std)
        return _read_only(np.array([self.horizontal_std, self.horizontal_std, self.vertical_std, t, t, y]))

    @functools.cached_property
    def taus(self) -> np.ndarray:
        """Correlation times of the six components, seconds, read-only (built once per config)."""
        return _read_only(np.array([self.position_tau] * 3 + [self.attitude_tau] * 3))

    def planar_variance(self, altitude: float, radius: float = 0.0) -> float:
        """Per-axis variance a back-projected ground point inherits, m² (small angles).

        Position error, plus the tilt error levered over ``altitude`` and the yaw
        error over the point's distance ``radius`` from the nadir (half of it
        per axis).
        """
        s = self.stds
        return float(s[0] ** 2 + (altitude * s[3]) ** 2 + 0.5 * (radius * s[5]) ** 2)


PERFECT_POSE = PoseErrorConfig()
"""The simulator's pose (the ``ideal`` sensor)."""

RTK_POSE = PoseErrorConfig(
    horizontal_std=0.01 * CEP_TO_SIGMA,
    vertical_std=0.015,
    position_tau=10.0,
    tilt_std=0.1,
    yaw_std=0.2,
    attitude_tau=10.0,
)
"""RTK-GNSS + MEMS-INS navigation.

Position: a u-blox ZED-F9P-class RTK receiver, "0.01 m + 1 ppm CEP" horizontal
(datasheet, RTK fixed; the 1 ppm of a few-km baseline adds millimetres), so
σ = 0.01 m / 1.1774 ≈ 8.5 mm per axis; height about 1.5× worse. Attitude: a
GNSS-aided MEMS INS of the SBG Ellipse / VectorNav VN-200 class, roll/pitch
≈ 0.1° and heading ≈ 0.2° (datasheet figures of that class with RTK aiding).
Correlation times of 10 s: RTK float/fix residuals and INS bias estimates
change over seconds to tens of seconds.
"""

STANDARD_GNSS_POSE = PoseErrorConfig(
    horizontal_std=1.5 * CEP_TO_SIGMA,
    vertical_std=2.5,
    position_tau=60.0,
    tilt_std=0.5,
    yaw_std=1.0,
    attitude_tau=20.0,
)
"""Single-frequency standard GNSS + hobby-autopilot attitude estimate.

Position: a u-blox NEO-M9N-class receiver, "1.5 m CEP" horizontal (datasheet,
open sky), σ = 1.5 / 1.1774 ≈ 1.27 m per axis, height ≈ 2.5 m (vertical
errors are typically 1.5–2× horizontal); the error wanders with the
constellation and the atmosphere over about a minute (τ = 60 s, a common
Gauss–Markov model of SPS errors). Attitude: the EKF of a PX4/ArduPilot
autopilot with a consumer MEMS IMU and magnetometer, roll/pitch ≈ 0.5°,
heading ≈ 1° (magnetometer-limited), τ = 20 s.
"""


@dataclass(frozen=True)
class PoseError:
    """Current navigation error: position (3,), metres; attitude (3,) roll/pitch/yaw, radians (world frame)."""

    position: np.ndarray
    attitude: np.ndarray


def pose_error_init(config: PoseErrorConfig, rng: np.random.Generator) -> PoseError:
    """A draw from the stationary distribution (the error when an episode starts)."""
    e = config.stds * rng.standard_normal(6)
    return PoseError(e[:3], e[3:])


def pose_error_step(error: PoseError, dt: float, config: PoseErrorConfig, rng: np.random.Generator) -> PoseError:
    """Advance the navigation error by ``dt`` seconds."""
    e = gauss_markov_step(np.r_[error.position, error.attitude], dt, config.taus, config.stds, rng)
    return PoseError(e[:3], e[3:])


def small_rotation(angles: np.ndarray) -> np.ndarray:
    """Rotation matrix of roll, pitch, yaw angles (radians) about world x, y, z: Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = np.asarray(angles, dtype=float).tolist()  # Python floats: the same IEEE products, cheaper than NumPy's
    return small_rotation_of(r, p, y)


def small_rotation_of(r: float, p: float, y: float) -> np.ndarray:
    """:func:`small_rotation` of the angles as three Python floats (radians), without an array to unpack."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def estimated_camera_pose(
    true_pose: CameraPose, error: PoseError, commanded_rotation: np.ndarray | None = None
) -> CameraPose:
    """The camera pose the drone believes it has.

    Args:
        true_pose: The camera's true pose.
        error: The navigation error.
        commanded_rotation: For a gimbal: the rotation the gimbal was commanded
            to (nadir at the body's true heading, since it follows the body's
            yaw); the estimate is that command turned by the heading error only
            (the gimbal levels itself, so the estimator's roll and pitch errors
            do not enter), and the gimbal's residual (true versus commanded)
            stays an unknown error. None for a
            rigid mount: the estimate is the true rotation turned by the whole
            attitude error.

    """
    if commanded_rotation is None:
        rot = small_rotation(error.attitude) @ true_pose.rotation
    else:
        rot = small_rotation(np.array([0.0, 0.0, error.attitude[2]])) @ np.asarray(commanded_rotation, dtype=float)
    return CameraPose(true_pose.position + error.position, rot)


POSE_COMPONENTS = 6
"""Components of the navigation error: x, y, z position (m), roll, pitch, yaw (rad)."""


def pose_error_start(config: PoseErrorConfig, normals: np.ndarray) -> np.ndarray:
    """Stationary start of the navigation error from standard normals (..., 6), as (..., 6)."""
    return config.stds * np.asarray(normals, dtype=float)


def pose_error_advance(
    state: np.ndarray, dt: np.ndarray | float, config: PoseErrorConfig, normals: np.ndarray
) -> np.ndarray:
    """Advance navigation errors (..., 6) by ``dt`` seconds (...,) with the given standard normals (..., 6).

    The exact discretization of :func:`gauss_markov_step`, batched, with its draws
    made by the caller: the 2-D twin and the MuJoCo environment take them from the
    same pre-drawn stream, so with the same seed and the same flight times they
    share the error path draw for draw.
    """
    dt = np.asarray(dt, dtype=float)[..., None]
    phi = np.exp(-dt / config.taus)
    return phi * np.asarray(state, dtype=float) + config.stds * np.sqrt(1.0 - phi**2) * normals


def ground_shift(offset: np.ndarray, altitude: float, error: np.ndarray, rigid: bool) -> np.ndarray:
    """Shift of back-projected ground points caused by the navigation error, (..., n, 2) metres.

    A point at planar ``offset`` (..., n, 2) from the camera, ``altitude`` metres
    below it, back-projected at the estimated pose lands at the true point plus the
    position error plus ω × d, d = (offset, −altitude), to first order in the
    attitude error ω (second-order terms are below a millimetre at the presets'
    angles). A rigid camera carries the whole attitude error; a gimbal levels
    itself, so only the heading error turns its view (:func:`estimated_camera_pose`).

    Args:
        offset: Ground points minus the camera's planar position, (..., n, 2).
        altitude: Camera height above the ground, metres.
        error: Navigation errors (..., 6): position (m) then roll, pitch, yaw (rad).
        rigid: Whether the camera is rigidly mounted (else on a gimbal).

    """
    error = np.asarray(error, dtype=float)[..., None, :]
    dx, dy = offset[..., 0], offset[..., 1]
    roll, pitch, yaw = error[..., 3], error[..., 4], error[..., 5]
    if not rigid:
        roll = pitch = 0.0
    sx = error[..., 0] - pitch * altitude - yaw * dy
    sy = error[..., 1] + roll * altitude + yaw * dx
    out = np.empty((*np.broadcast(sx, sy).shape, 2))
    out[..., 0], out[..., 1] = sx, sy
    return out
