"""Multicopter flight model for the mocap quadrotor: path, attitude, camera mount.

One environment step flies rest-to-rest from the step's start waypoint to its
end waypoint. The path is a straight line with a smooth scalar profile s(t)
(minimum-jerk or trapezoidal velocity) whose duration is the nominal step
duration, stretched where needed so that speed and acceleration stay within the
vehicle's limits. A multicopter's attitude follows from its acceleration by
differential flatness: the thrust vector is parallel to a + g·ẑ, which fixes
roll and pitch, and the heading (yaw) is held. A hover attitude disturbance
(wind gusts, the attitude loop's tracking error) can be added on top.

The downward camera is either on a stabilizing gimbal (it points at the nadir
whatever the body does, up to a small time-correlated residual) or rigidly
mounted (it tilts with the body).

Rotations are 3×3 matrices whose columns are the frame's axes in the world
(world: x east, y north, z up). Camera rotations use the OpenCV camera axes of
:mod:`perception.camera`; the nadir camera of the scene (image right = +x,
image up = +y) is :data:`NADIR_CAMERA`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.pose import small_rotation

GRAVITY = 9.81
"""Standard gravity, m/s²."""
NADIR_CAMERA = np.diag([1.0, -1.0, -1.0])
"""Camera rotation of a level, downward camera at yaw 0 (OpenCV axes: x = +x, y = −y, z = −z)."""
PROFILES = ("linear", "min_jerk", "trapezoidal")
"""Velocity profiles: constant velocity (the kinematic ``ideal``), minimum jerk, trapezoidal."""
MOUNTS = ("gimbal", "rigid")
"""Camera mounts."""
MIN_JERK_PEAK_SPEED = 1.875
"""Peak of ds/dτ of the minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (at τ = 1/2)."""
MIN_JERK_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
"""Peak of |d²s/dτ²| of the minimum-jerk profile (at τ = 1/2 ± √3/6)."""
_GL_TO_CV = np.diag([1.0, -1.0, -1.0])


def _check(owner: str, name: str, value: float, positive: bool) -> None:
    ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    if not ok or value < 0 or (positive and value == 0):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"{owner}.{name} must be a finite number {bound}, got {value!r}")


@dataclass(frozen=True)
class FlightConfig:
    """How the quadrotor flies one step.

    Defaults are PX4 multicopter defaults for automatic flight: cruise speed
    ``MPC_XY_CRUISE`` = 5 m/s and horizontal acceleration ``MPC_ACC_HOR`` =
    3 m/s² (PX4 parameter reference), i.e. a tilt of at most atan(3 / 9.81) ≈ 17°.

    Attributes:
        profile: One of :data:`PROFILES`.
        step_duration: Nominal duration of one step, seconds; longer where the
            limits need it (:func:`segment_duration`).
        max_speed: Speed limit, m/s.
        max_acceleration: Horizontal acceleration limit, m/s².
        yaw_deg: Heading held during the flight, degrees (0: body x east).
        attitude_jitter_std: σ of the roll and pitch disturbance about the
            flatness attitude, degrees (0: none).
        attitude_jitter_tau: Its correlation time, seconds.

    """

    profile: str = "min_jerk"
    step_duration: float = 2.0
    max_speed: float = 5.0
    max_acceleration: float = 3.0
    yaw_deg: float = 0.0
    attitude_jitter_std: float = 0.0
    attitude_jitter_tau: float = 0.5

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"unknown flight profile {self.profile!r}; choose from {list(PROFILES)}")
        for name in ("step_duration", "max_speed", "max_acceleration", "attitude_jitter_tau"):
            _check("FlightConfig", name, getattr(self, name), positive=True)
        _check("FlightConfig", "attitude_jitter_std", self.attitude_jitter_std, positive=False)
        if not math.isfinite(self.yaw_deg):
            raise ValueError(f"FlightConfig.yaw_deg must be finite, got {self.yaw_deg!r}")


@dataclass(frozen=True)
class CameraMountConfig:
    """How the downward camera is mounted.

    The gimbal default: 3-axis brushless gimbals specify an angular vibration
    range of ±0.01–0.02° (DJI Zenmuse H20: ±0.01°; Gremsy T3: ±0.02°, datasheets);
    the absolute pointing, which also carries the gimbal IMU's own attitude error
    and the camera-to-IMU alignment, is taken as σ = 0.1° per axis, wandering
    over τ = 2 s.

    Attributes:
        mount: One of :data:`MOUNTS`.
        residual_std: σ of the gimbal's pointing residual per axis (roll, pitch,
            yaw), degrees; unused for a rigid mount.
        residual_tau: Its correlation time, seconds.

    """

    mount: str = "gimbal"
    residual_std: float = 0.1
    residual_tau: float = 2.0

    def __post_init__(self) -> None:
        if self.mount not in MOUNTS:
            raise ValueError(f"unknown camera mount {self.mount!r}; choose from {list(MOUNTS)}")
        _check("CameraMountConfig", "residual_std", self.residual_std, positive=False)
        _check("CameraMountConfig", "residual_tau", self.residual_tau, positive=True)


def segment_duration(distance: float, config: FlightConfig) -> float:
    """Duration of a rest-to-rest flight over ``distance`` metres, seconds.

    The nominal step duration, or the shortest duration the profile can fly the
    distance in within the speed and acceleration limits if that is longer (a
    ``linear`` profile is limited by speed only).
    """
    _check("segment_duration", "distance", distance, positive=False)
    # segment_durations' formulas on one float (its tests hold the two equal to the bit).
    v, a, d = config.max_speed, config.max_acceleration, float(distance)
    if config.profile == "linear":
        shortest = d / v
    elif config.profile == "min_jerk":
        shortest = max(MIN_JERK_PEAK_SPEED * d / v, math.sqrt(MIN_JERK_PEAK_ACCELERATION * d / a))
    else:
        shortest = 2.0 * math.sqrt(d / a) if d <= v * v / a else d / v + v / a
    return float(max(config.step_duration, shortest))


def segment_durations(distance: np.ndarray, config: FlightConfig) -> np.ndarray:
    """:func:`segment_duration` of many distances (..., metres, finite and >= 0), seconds (...).

    The batched 2-D twin advances its navigation error by these flight times, so
    it uses the very formula the MuJoCo flight does.
    """
    v, a, d = config.max_speed, config.max_acceleration, np.asarray(distance, dtype=float)
    if config.profile == "linear":
        shortest = d / v
    elif config.profile == "min_jerk":
        shortest = np.maximum(MIN_JERK_PEAK_SPEED * d / v, np.sqrt(MIN_JERK_PEAK_ACCELERATION * d / a))
    else:  # trapezoidal, minimum time: triangular below d = v²/a, else with a cruise phase
        shortest = np.where(d <= v * v / a, 2.0 * np.sqrt(d / a), d / v + v / a)
    return np.maximum(config.step_duration, shortest)


def scalar_profile(
    t: np.ndarray, distance: float, duration: float, profile: str, max_acceleration: float = math.inf
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance along the path, speed and acceleration at times ``t``.

    Rest-to-rest over ``[0, duration]``; before 0 at the start, after ``duration``
    at rest at the end (``t`` is clipped). The trapezoid accelerates at
    ``max_acceleration`` to the cruise speed that makes it arrive at ``duration``.

    Args:
        t: Times, seconds, any shape.
        distance: Path length, metres.
        duration: Flight duration, seconds (>= what the profile needs, see :func:`segment_duration`).
        profile: One of :data:`PROFILES`.
        max_acceleration: The trapezoid's acceleration, m/s².

    Returns:
        ``(s, v, a)`` arrays shaped like ``t``: metres, m/s, m/s².

    Raises:
        ValueError: For an unknown profile, or a trapezoid that cannot make ``duration``.

    """
    if profile not in PROFILES:
        raise ValueError(f"unknown flight profile {profile!r}; choose from {list(PROFILES)}")
    _check("scalar_profile", "duration", duration, positive=True)
    t = np.clip(np.asarray(t, dtype=float), 0.0, duration)
    d, T = float(distance), float(duration)
    if profile == "linear":
        s = d * t / T
        v = np.where((t > 0) & (t < T), d / T, 0.0)
        return s, v, np.zeros_like(t)
    if profile == "min_jerk":
        tau = t / T
        s = d * tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        v = d / T * 30.0 * tau**2 * (1.0 - tau) ** 2
        a = d / T**2 * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
        return s, v, a
    acc = float(max_acceleration)
    cruise, ta = trapezoid_cruise(d, T, acc)
    rising, falling = t < ta, t > T - ta
    tf = T - t
    s = np.where(
        rising, 0.5 * acc * t**2, np.where(falling, d - 0.5 * acc * tf**2, 0.5 * acc * ta**2 + cruise * (t - ta))
    )
    v = np.where(rising, acc * t, np.where(falling, acc * tf, cruise))
    a = np.where(rising, acc, np.where(falling, -acc, 0.0))
    a = np.where((t <= 0) | (t >= T), 0.0, a)
    return s, v, a


def trapezoid_cruise(d: float, T: float, acc: float) -> tuple[float, float]:
    """The cruise speed (m/s) and acceleration time (s) of a trapezoid that flies ``d`` m in ``T`` s at ``acc`` m/s².

    Raises:
        ValueError: If no trapezoid at ``acc`` makes it in ``T`` s.

    """
    disc = (acc * T) ** 2 - 4.0 * acc * d
    if disc < -1e-9 * max(1.0, (acc * T) ** 2):
        raise ValueError(f"a trapezoid at {acc} m/s² cannot fly {d} m in {T} s (needs {2 * math.sqrt(d / acc):.3g} s)")
    cruise = 0.5 * (acc * T - math.sqrt(max(disc, 0.0)))
    return cruise, (cruise / acc if acc > 0 else 0.0)


def end_acceleration(t: float, distance: float, duration: float, profile: str, max_acceleration: float) -> float:
    """The acceleration of :func:`scalar_profile` at one time ``t`` (seconds), m/s², in scalar arithmetic.

    The same operations in the same order as ``scalar_profile(...)[2]`` (tested to
    the bit), for the one sample a step needs when nobody looks at its substeps.

    Raises:
        ValueError: For an unknown profile, or a trapezoid that cannot make ``duration``.

    """
    if profile not in PROFILES:
        raise ValueError(f"unknown flight profile {profile!r}; choose from {list(PROFILES)}")
    _check("end_acceleration", "duration", duration, positive=True)
    d, T = float(distance), float(duration)
    t = min(max(float(t), 0.0), T)
    if profile == "linear":
        return 0.0
    if profile == "min_jerk":
        tau = t / T
        return d / T**2 * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    acc = float(max_acceleration)
    cruise, ta = trapezoid_cruise(d, T, acc)
    if t <= 0 or t >= T:
        return 0.0
    return acc if t < ta else -acc if t > T - ta else 0.0


def sample_segment(
    start: np.ndarray, goal: np.ndarray, times: np.ndarray, duration: float, config: FlightConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration (k, 3) of the flight ``start`` → ``goal`` at ``times`` (k,).

    Raises:
        ValueError: For non-finite waypoints.

    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    if not (np.all(np.isfinite(start)) and np.all(np.isfinite(goal))):
        raise ValueError("waypoints must be finite")
    delta = goal - start
    dist = float(np.linalg.norm(delta))
    unit = delta / dist if dist > 0 else np.zeros_like(delta)
    s, v, a = scalar_profile(np.atleast_1d(times), dist, duration, config.profile, config.max_acceleration)
    return start + s[:, None] * unit, v[:, None] * unit, a[:, None] * unit


def thrust_attitude(acceleration: np.ndarray, yaw: float = 0.0, gravity: float = GRAVITY) -> np.ndarray:
    """Body rotation(s) of a multicopter flying with ``acceleration`` (differential flatness).

    The body z axis is the thrust direction (a + g·ẑ)/‖a + g·ẑ‖; the body x axis
    is normal to it and to the horizontal direction left of the heading, so the
    ZYX yaw is ``yaw``. For a constant
    horizontal acceleration a the tilt is atan(a / g).

    Args:
        acceleration: World accelerations (..., 3), m/s².
        yaw: Heading, radians.
        gravity: Gravity, m/s².

    Returns:
        Rotations (..., 3, 3).

    Raises:
        ValueError: Where the thrust would vanish (free fall).

    """
    thrust = np.asarray(acceleration, dtype=float) + np.array([0.0, 0.0, gravity])
    norm = np.linalg.norm(thrust, axis=-1, keepdims=True)
    if np.any(norm < 1e-9):
        raise ValueError("zero thrust: the acceleration cancels gravity")
    z = thrust / norm
    # Mellinger & Kumar (ICRA 2011): x_b ⊥ y_c = (−sin ψ, cos ψ, 0), so the ZYX yaw is exactly ψ.
    side = np.broadcast_to(np.array([-math.sin(yaw), math.cos(yaw), 0.0]), z.shape)
    out = np.empty((*z.shape, 3))
    x, y = out[..., 0], out[..., 1]
    _cross(side, z, x)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    _cross(z, x, y)
    out[..., 2] = z
    return out


def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out[...] = a × b`` for (..., 3) arrays: the products and differences of ``np.cross``, in its order."""
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def thrust_attitude_one(acceleration: np.ndarray, yaw: float = 0.0, gravity: float = GRAVITY) -> np.ndarray:
    """:func:`thrust_attitude` of one acceleration (3,) in scalar arithmetic, (3, 3).

    The same operations in the same order as a row of the vectorized form (the
    norms sum x² + y² first, then z², as NumPy's reduction over the last axis
    does), so the result equals that row to the bit at a fraction of the cost of
    NumPy calls on three numbers.

    Raises:
        ValueError: Where the thrust would vanish (free fall).

    """
    ax, ay, az = (float(v) for v in acceleration)
    tx, ty, tz = ax + 0.0, ay + 0.0, az + gravity
    norm = math.sqrt(tx * tx + ty * ty + tz * tz)
    if norm < 1e-9:
        raise ValueError("zero thrust: the acceleration cancels gravity")
    zx, zy, zz = tx / norm, ty / norm, tz / norm
    sx, sy, sz = -math.sin(yaw), math.cos(yaw), 0.0
    xx, xy, xz = sy * zz - sz * zy, sz * zx - sx * zz, sx * zy - sy * zx
    xn = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / xn, xy / xn, xz / xn
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return np.array([[xx, yx, zx], [xy, yy, zy], [xz, yz, zz]])


def tilt_angle(rotation: np.ndarray) -> np.ndarray:
    """Angle between the body z axis and the world vertical, radians (..., from (..., 3, 3))."""
    return np.arccos(np.clip(np.asarray(rotation)[..., 2, 2], -1.0, 1.0))


def yaw_rotation(yaw: float) -> np.ndarray:
    """Rotation about the world z axis by ``yaw`` radians."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def body_rotation(acceleration: np.ndarray, yaw: float, jitter: np.ndarray | None = None) -> np.ndarray:
    """Flatness attitude at one acceleration (3,), turned by a roll/pitch ``jitter`` (2,) in radians."""
    rot = thrust_attitude(acceleration, yaw)
    if jitter is not None:
        rot = small_rotation(np.array([jitter[0], jitter[1], 0.0])) @ rot
    return rot


def camera_rotation(
    body: np.ndarray, mount: str, yaw: float = 0.0, residual: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """True and commanded camera rotations (OpenCV axes) for a body rotation.

    Args:
        body: Body rotation (3, 3).
        mount: ``"gimbal"``: the camera is held at the nadir at heading ``yaw``,
            turned by the gimbal's ``residual`` (roll, pitch, yaw, radians);
            ``"rigid"``: the camera tilts with the body (nadir at hover).
        yaw: Heading the gimbal follows, radians.
        residual: Gimbal pointing residual (3,), radians (None: none).

    Returns:
        ``(true, commanded)``: for a rigid mount both are the body's camera.

    """
    if mount not in MOUNTS:
        raise ValueError(f"unknown camera mount {mount!r}; choose from {list(MOUNTS)}")
    if mount == "rigid":
        rot = np.asarray(body, dtype=float) @ NADIR_CAMERA
        return rot, rot
    commanded = yaw_rotation(yaw) @ NADIR_CAMERA
    true = commanded if residual is None else small_rotation(residual) @ commanded
    return true, commanded


def rotation_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), MuJoCo's order, of a rotation matrix (3, 3); w >= 0."""
    m = np.asarray(rotation, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def camera_quat_in_body(body: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """MuJoCo ``cam_quat`` (relative to the body, OpenGL camera axes) that gives the camera rotation ``camera``.

    MuJoCo's camera frame has y up and looks along −z; ``cam_xmat = body @ R(cam_quat)``
    and the OpenCV rotation is ``cam_xmat @ diag(1, −1, −1)``.
    """
    return rotation_to_quat(np.asarray(body, dtype=float).T @ np.asarray(camera, dtype=float) @ _GL_TO_CV)


def small_rotations(angles: np.ndarray) -> np.ndarray:
    """:func:`perception.pose.small_rotation` of many (roll, pitch, yaw) triples at once: (k, 3) -> (k, 3, 3)."""
    a = np.asarray(angles, dtype=float).reshape(-1, 3)
    cr, sr = np.cos(a[:, 0]), np.sin(a[:, 0])
    cp, sp = np.cos(a[:, 1]), np.sin(a[:, 1])
    cy, sy = np.cos(a[:, 2]), np.sin(a[:, 2])
    out = np.empty((len(a), 3, 3))
    out[:, 0, 0] = cy * cp
    out[:, 0, 1] = cy * sp * sr - sy * cr
    out[:, 0, 2] = cy * sp * cr + sy * sr
    out[:, 1, 0] = sy * cp
    out[:, 1, 1] = sy * sp * sr + cy * cr
    out[:, 1, 2] = sy * sp * cr - cy * sr
    out[:, 2, 0] = -sp
    out[:, 2, 1] = cp * sr
    out[:, 2, 2] = cp * cr
    return out


def gauss_markov_path(start: np.ndarray, k: int, dt: float, tau: float, std: float, rng: np.random.Generator):
    """``k`` further values (k, ...) of Gauss–Markov processes from ``start``, spacing ``dt`` (exact).

    The draws are one array (k, ...) of standard normals (:func:`gauss_markov_noise`);
    the recursion e ← φ e + w runs on Python floats (:func:`gauss_markov_run`).
    """
    noise, phi = gauss_markov_noise(start, k, dt, tau, std, rng)
    return gauss_markov_run(start, noise, phi)


def gauss_markov_noise(
    start: np.ndarray, k: int, dt: float, tau: float, std: float, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    """The draws of :func:`gauss_markov_path`: its scaled normals w (k, ...) and the factor φ = exp(−dt/τ)."""
    start = np.asarray(start, dtype=float)
    phi = math.exp(-dt / tau) if dt > 0 else 1.0
    return std * math.sqrt(1.0 - phi * phi) * rng.standard_normal((k, *start.shape)), phi


def gauss_markov_run(start: np.ndarray, noise: np.ndarray, phi: float) -> np.ndarray:
    """The values (k, ...) of e ← φ e + w from ``start`` over the draws ``noise`` (k, ...).

    On Python floats, one component at a time (k is the substep count, 10, over
    two or three components: NumPy calls on such tiny vectors cost more than the
    arithmetic), the same two IEEE operations per value as on arrays.
    """
    k = len(noise)
    columns = []
    for value, draws in zip(np.asarray(start, dtype=float).ravel().tolist(), noise.reshape(k, -1).T.tolist(),
                            strict=True):  # fmt: skip
        column = []
        for n in draws:
            value = phi * value + n
            column.append(value)
        columns.append(column)
    return np.array(columns, dtype=float).T.reshape(noise.shape)


def gauss_markov_end(start: np.ndarray, noise: np.ndarray, phi: float) -> np.ndarray:
    """The last row of :func:`gauss_markov_run` (shaped like ``start``), by the same operations, keeping no other."""
    start = np.asarray(start, dtype=float)
    out = []
    for value, draws in zip(start.ravel().tolist(), noise.reshape(len(noise), -1).T.tolist(), strict=True):
        for n in draws:
            value = phi * value + n
        out.append(value)
    return np.array(out, dtype=float).reshape(start.shape)
