"""The flight model: velocity profiles, attitude from thrust, camera mounts."""

import math

import numpy as np
import pytest

from perception.camera import CameraPose
from perception.pose import gauss_markov_sequence
from sim.mujoco.flight import (
    GRAVITY,
    NADIR_CAMERA,
    CameraMountConfig,
    FlightConfig,
    camera_quat_in_body,
    camera_rotation,
    end_acceleration,
    rotation_to_quat,
    sample_segment,
    scalar_profile,
    segment_duration,
    segment_durations,
    thrust_attitude,
    thrust_attitude_one,
    tilt_angle,
    yaw_rotation,
)


@pytest.mark.parametrize("acc", [0.5, 2.0, 4.0, 9.81])
@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, -1.0), (0.6, 0.8)])
def test_tilt_of_constant_acceleration(acc, direction):
    a = np.array([direction[0] * acc, direction[1] * acc, 0.0])
    rot = thrust_attitude(a, yaw=0.3)
    assert tilt_angle(rot) == pytest.approx(math.atan(acc / GRAVITY), abs=1e-12)
    assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-12) and np.linalg.det(rot) == pytest.approx(1.0)
    # The body leans into the acceleration: thrust's horizontal part points along a.
    assert np.allclose(rot[:2, 2] / np.linalg.norm(rot[:2, 2]), direction, atol=1e-12)


def test_yaw_is_held_and_hover_is_level():
    rot = thrust_attitude(np.zeros(3), yaw=0.7)
    assert np.allclose(rot, yaw_rotation(0.7), atol=1e-12)
    tilted = thrust_attitude(np.array([0.0, 3.0, 0.0]), yaw=0.7)
    heading = tilted[:2, 0]
    assert math.atan2(heading[1], heading[0]) == pytest.approx(0.7, abs=1e-9)
    with pytest.raises(ValueError, match="zero thrust"):
        thrust_attitude(np.array([0.0, 0.0, -GRAVITY]))


@pytest.mark.parametrize("profile", ["min_jerk", "trapezoidal", "linear"])
@pytest.mark.parametrize("goal", [(3.0, 0.0), (3.0, 3.0), (0.2, -0.1)])
def test_profile_reaches_waypoint_at_rest_within_limits(profile, goal):
    cfg = FlightConfig(profile=profile)
    start, goal = np.array([1.0, -2.0, 6.0]), np.array([1.0 + goal[0], -2.0 + goal[1], 6.0])
    dist = float(np.linalg.norm(goal - start))
    duration = segment_duration(dist, cfg)
    assert duration >= cfg.step_duration
    t = np.linspace(0.0, duration, 4001)
    pos, vel, acc = sample_segment(start, goal, t, duration, cfg)
    assert np.allclose(pos[0], start) and np.allclose(pos[-1], goal, atol=1e-9)
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() <= cfg.max_speed * (1 + 1e-9)
    if profile != "linear":
        assert speed[-1] == pytest.approx(0.0, abs=1e-9) and speed[0] == pytest.approx(0.0, abs=1e-9)
        assert np.linalg.norm(acc, axis=1).max() <= cfg.max_acceleration * (1 + 1e-6)
        assert np.linalg.norm(acc[-1]) == pytest.approx(0.0, abs=1e-9)
    # velocity and acceleration are the derivatives of the path
    dt = t[1] - t[0]
    assert np.allclose(np.gradient(pos, dt, axis=0)[5:-5], vel[5:-5], atol=2e-3 * max(1.0, dist))
    if profile == "min_jerk":
        assert np.allclose(np.gradient(vel, dt, axis=0)[5:-5], acc[5:-5], atol=2e-3 * max(1.0, dist))


def test_limits_stretch_the_step():
    cfg = FlightConfig(profile="min_jerk", step_duration=1.0, max_acceleration=3.0, max_speed=5.0)
    d = 3.0 * math.sqrt(2.0)
    duration = segment_duration(d, cfg)
    assert duration == pytest.approx(math.sqrt(10.0 / math.sqrt(3.0) * d / 3.0))
    _, _, a = scalar_profile(np.linspace(0, duration, 20001), d, duration, "min_jerk")
    assert np.abs(a).max() == pytest.approx(3.0, rel=1e-4)  # at the limit exactly
    # a trapezoid at minimum time: triangular below v²/a
    trap = FlightConfig(profile="trapezoidal", step_duration=0.1)
    assert segment_duration(2.0, trap) == pytest.approx(2.0 * math.sqrt(2.0 / 3.0))
    assert segment_duration(20.0, trap) == pytest.approx(20.0 / 5.0 + 5.0 / 3.0)
    with pytest.raises(ValueError, match="cannot fly"):
        scalar_profile(np.array([0.5]), 10.0, 1.0, "trapezoidal", 3.0)


def test_one_row_thrust_attitude_equals_the_vectorized_rows_to_the_bit():
    rng = np.random.default_rng(3)
    acc = rng.normal(0.0, 3.0, (2000, 3))
    acc[::4, 2] = 0.0
    acc[::7] = 0.0  # hover: signed zeros must match too
    for yaw in (0.0, 0.7, -2.9):
        rows = thrust_attitude(acc, yaw)
        one = np.array([thrust_attitude_one(a, yaw) for a in acc])
        assert rows.tobytes() == one.tobytes()
    with pytest.raises(ValueError, match="zero thrust"):
        thrust_attitude_one(np.array([0.0, 0.0, -GRAVITY]))


@pytest.mark.parametrize("profile", ["min_jerk", "trapezoidal", "linear"])
def test_end_acceleration_equals_the_profile_to_the_bit(profile):
    rng = np.random.default_rng(4)
    cfg = FlightConfig(profile=profile)
    for _ in range(200):
        d = float(rng.uniform(0.0, 12.0))
        duration = segment_duration(d, cfg) * float(rng.choice([1.0, 1.3]))
        t = np.r_[rng.uniform(-0.1, 1.1, 20) * duration, 0.0, duration, duration * 10 / 10]
        _, _, a = scalar_profile(t, d, duration, profile, cfg.max_acceleration)
        one = [end_acceleration(float(x), d, duration, profile, cfg.max_acceleration) for x in t]
        assert np.array(one).tobytes() == a.tobytes()


@pytest.mark.parametrize("profile", ["min_jerk", "trapezoidal", "linear"])
def test_one_segment_duration_equals_the_batched_ones_to_the_bit(profile):
    cfg = FlightConfig(profile=profile, step_duration=0.1)
    d = np.r_[np.random.default_rng(5).uniform(0.0, 30.0, 2000), 0.0, cfg.max_speed**2 / cfg.max_acceleration]
    one = np.array([segment_duration(float(x), cfg) for x in d])
    assert one.tobytes() == segment_durations(d, cfg).tobytes()


def test_gimbal_keeps_nadir_and_rigid_tilts():
    body = thrust_attitude(np.array([3.0, 0.0, 0.0]))
    true, commanded = camera_rotation(body, "gimbal", yaw=0.0)
    assert np.allclose(true, NADIR_CAMERA) and np.allclose(commanded, NADIR_CAMERA)
    rigid, _ = camera_rotation(body, "rigid")
    optical = rigid[:, 2]
    assert math.acos(-optical[2]) == pytest.approx(math.atan(3.0 / GRAVITY))
    residual = np.radians([0.1, -0.05, 0.02])
    true, commanded = camera_rotation(body, "gimbal", residual=residual)
    angle = math.acos(np.clip((np.trace(commanded.T @ true) - 1) / 2, -1, 1))
    assert angle == pytest.approx(np.linalg.norm(residual), rel=1e-3)
    with pytest.raises(ValueError, match="choose from"):
        camera_rotation(body, "suction-cup")


def test_gimbal_residual_statistics():
    cfg = CameraMountConfig(residual_std=0.1, residual_tau=2.0)
    dt, n = 0.5, 200_000
    x = gauss_markov_sequence(n, dt, cfg.residual_tau, math.radians(cfg.residual_std), np.random.default_rng(0))
    assert np.degrees(x.std()) == pytest.approx(0.1, rel=0.03)
    lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert lag1 == pytest.approx(math.exp(-dt / cfg.residual_tau), abs=0.01)


def test_camera_quat_reproduces_the_rotation():
    rng = np.random.default_rng(1)
    for _ in range(20):
        body = thrust_attitude(rng.normal(0, 3, 3) * [1, 1, 0], yaw=rng.uniform(-3, 3))
        cam, _ = camera_rotation(body, "gimbal", yaw=0.4, residual=rng.normal(0, 0.01, 3))
        q = camera_quat_in_body(body, cam)
        w, x, y, z = q
        rel = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        xmat = body @ rel
        assert np.allclose(CameraPose.from_opengl(np.zeros(3), xmat).rotation, cam, atol=1e-9)
    assert np.allclose(rotation_to_quat(np.eye(3)), [1, 0, 0, 0])
    assert np.allclose(rotation_to_quat(np.diag([1.0, -1.0, -1.0])), [0, 1, 0, 0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"profile": "bang-bang"}, "choose from"),
        ({"step_duration": 0.0}, "step_duration"),
        ({"max_acceleration": -1.0}, "max_acceleration"),
        ({"attitude_jitter_std": -0.1}, "attitude_jitter_std"),
        ({"max_speed": float("nan")}, "max_speed"),
    ],
)
def test_bad_flight_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FlightConfig(**kwargs)


def test_bad_mount_settings():
    with pytest.raises(ValueError, match=r"choose from \['gimbal', 'rigid'\]"):
        CameraMountConfig(mount="handheld")
    with pytest.raises(ValueError, match="residual_std"):
        CameraMountConfig(residual_std=-0.1)
