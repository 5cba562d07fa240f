"""Kalman, information and log-det functions against full-matrix references."""

import numpy as np
import pytest
from scipy.linalg import block_diag

from sim.config import SensorConfig
from sim.fov import in_fov, probit, soft_visibility
from sim.information import (
    filter_update,
    information_update,
    kalman_mean_update,
    log_det,
    log_det_gain,
    sensed_update,
)


def full_matrix(diag):
    return block_diag(*[np.diag(d) for d in diag])


def test_log_det_matches_slogdet_of_full_matrix():
    rng = np.random.default_rng(0)
    info = rng.uniform(0.1, 50, (7, 5, 2))
    for b in range(7):
        sign, expected = np.linalg.slogdet(full_matrix(info[b]))
        assert sign == 1
        assert log_det(info[b]) == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(log_det(info), [np.linalg.slogdet(full_matrix(i))[1] for i in info], rtol=1e-12)


def test_log_det_gain_sums_to_log_det_difference():
    rng = np.random.default_rng(1)
    before = rng.uniform(0.5, 10, (3, 4, 2))
    after = before + rng.uniform(0, 4, (3, 4, 2))
    gains = log_det_gain(before, after)
    assert gains.shape == (3, 4)
    np.testing.assert_allclose(gains.sum(-1), log_det(after) - log_det(before), rtol=1e-10)


def test_kalman_mean_update_matches_covariance_form():
    rng = np.random.default_rng(2)
    sigma = 0.5
    mean = rng.normal(size=(6, 2))
    info = rng.uniform(0.3, 20, (6, 2))
    z = rng.normal(size=(6, 2))
    measured = np.array([True, False, True, True, False, True])
    got = kalman_mean_update(mean, info, z, measured, sigma**2)
    for j in range(6):
        if not measured[j]:
            np.testing.assert_array_equal(got[j], mean[j])
            continue
        cov = np.linalg.inv(np.diag(info[j]))
        gain = cov @ np.linalg.inv(cov + sigma**2 * np.eye(2))
        np.testing.assert_allclose(got[j], mean[j] + gain @ (z[j] - mean[j]), rtol=1e-12)


def test_information_update_elementwise():
    rng = np.random.default_rng(3)
    info = rng.uniform(0.5, 5, (2, 3, 2))
    vis = rng.uniform(0, 1, (2, 3))
    got = information_update(info, vis, 4.0)
    for b in range(2):
        for j in range(3):
            expected = np.diag(info[b, j]) + vis[b, j] * np.eye(2) / 0.5**2
            np.testing.assert_allclose(got[b, j], np.diag(expected))


def test_filter_update_follows_spec_order():
    sensor = SensorConfig()
    rng = np.random.default_rng(4)
    agent = np.array([0.5, -0.2])
    mean = rng.uniform(-3, 3, (5, 2))
    info = np.full((5, 2), 0.5)
    z = mean + 0.1
    measured = np.array([True, True, False, False, True])
    out = filter_update(agent, mean, info, z, measured, sensor)
    # Step 3 uses the prior information; step 4 evaluates the FoV at the updated estimate.
    mean_ref = kalman_mean_update(mean, info, z, measured, sensor.sigma**2)
    vis_ref = soft_visibility(agent, mean_ref, sensor)
    np.testing.assert_allclose(out.mean, mean_ref)
    np.testing.assert_allclose(out.visibility, vis_ref)
    np.testing.assert_allclose(out.info, info + vis_ref[:, None] / sensor.sigma**2)
    assert out.gains.sum() == pytest.approx(log_det(out.info) - log_det(info))


def test_information_grows_by_at_most_one_measurement_per_step_and_accumulates():
    """Each step adds visibility · M with visibility in [0, 1], and the episode's Y is Y₀ plus their sum."""
    sensor = SensorConfig()
    rng = np.random.default_rng(5)
    mean = rng.uniform(-5, 5, (8, 2))
    info0 = np.full((8, 2), 0.5)
    info, added = info0, np.zeros(8)
    for _ in range(30):
        agent = rng.uniform(-5, 5, 2)
        measured = rng.random(8) < 0.5
        out = filter_update(agent, mean, info, mean + rng.normal(0, 0.5, (8, 2)), measured, sensor)
        step = out.info - info
        np.testing.assert_array_equal(step[:, 0], step[:, 1])  # isotropic: M = I / σ²
        assert np.all(step >= 0) and np.all(step <= sensor.measurement_info)
        # The gain of a landmark is at most that of a full measurement.
        assert np.all(out.gains <= 2 * np.log1p(sensor.measurement_info / info[:, 0]) + 1e-12)
        np.testing.assert_allclose(step[:, 0], out.visibility * sensor.measurement_info, rtol=1e-9, atol=1e-12)
        added += out.visibility
        mean, info = out.mean, out.info
    np.testing.assert_allclose(info, info0 + added[:, None] * sensor.measurement_info, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(full_matrix(info)) > 0)


# -- the sensed information (docs/METHOD.md §4) ------------------------------------------
def brute_force_sensed(sensed_info, measured, meas_var):
    """Yₛ += V⁻¹ for each measured landmark, with full 2×2 matrices and slogdet, one landmark at a time."""
    new, gains = sensed_info.copy(), np.zeros(measured.shape)
    for idx in np.ndindex(measured.shape):
        if not measured[idx]:
            continue
        before = np.diag(sensed_info[idx])
        after = before + np.linalg.inv(np.diag(meas_var[idx]))
        new[idx] = np.diag(after)
        gains[idx] = np.linalg.slogdet(after)[1] - np.linalg.slogdet(before)[1]
    return new, gains


def test_sensed_update_matches_a_brute_force_loop():
    sensor = SensorConfig()
    rng = np.random.default_rng(6)
    ys = rng.uniform(0.5, 30, (4, 6, 2))
    measured = rng.random((4, 6)) < 0.5
    # Default: M = I / σ², the reward's M.
    out = sensed_update(ys, measured, sensor)
    ref_info, ref_gains = brute_force_sensed(ys, measured, np.full((4, 6, 2), sensor.sigma**2))
    np.testing.assert_allclose(out.info, ref_info, rtol=1e-12)
    np.testing.assert_allclose(out.gains, ref_gains, rtol=1e-10, atol=1e-13)
    assert np.all(out.gains[~measured] == 0) and np.all(out.gains[measured] > 0)
    # A per-measurement variance (one per landmark, or per axis) replaces σ².
    var = rng.uniform(0.05, 2.0, (4, 6, 1))
    out = sensed_update(ys, measured, sensor, meas_var=var)
    ref_info, ref_gains = brute_force_sensed(ys, measured, np.repeat(var, 2, axis=-1))
    np.testing.assert_allclose(out.info, ref_info, rtol=1e-12)
    np.testing.assert_allclose(out.gains, ref_gains, rtol=1e-10, atol=1e-13)


def test_sensed_update_ignores_placeholder_variances_and_padding():
    sensor = SensorConfig()
    ys = np.array([[1.0, 1.0], [2.0, 2.0], [0.0, 0.0]])
    measured = np.array([True, False, True])
    var = np.array([[0.25], [np.nan], [0.0]])  # unmeasured and padding slots carry junk
    with np.errstate(all="raise"):
        out = sensed_update(ys, measured, sensor, meas_var=var, mask=np.array([True, True, False]))
    np.testing.assert_array_equal(out.info, [[5.0, 5.0], [2.0, 2.0], [0.0, 0.0]])
    np.testing.assert_allclose(out.gains, [2 * np.log(5.0), 0.0, 0.0])


def walk(landmarks, agents, estimates_exact, rng, sensor):
    """Run the filter and the sensed update along ``agents``; per-landmark totals (reward, sensed)."""
    n = len(landmarks)
    mean = landmarks.copy() if estimates_exact else landmarks + rng.normal(0, sensor.sigma, (n, 2))
    info = np.full((n, 2), 0.5)
    sensed = info.copy()
    reward, sensed_total = np.zeros(n), np.zeros(n)
    for agent in agents:
        measured = in_fov(agent, landmarks, sensor)
        z = landmarks if estimates_exact else landmarks + rng.normal(0, sensor.sigma, (n, 2))
        belief = filter_update(agent, mean, info, z, measured, sensor)
        step = sensed_update(sensed, measured, sensor)
        reward += belief.gains
        sensed_total += step.gains
        mean, info, sensed = belief.mean, belief.info, step.info
    return reward, sensed_total


def test_never_measured_landmark_gains_reward_but_no_sensed_information():
    sensor = SensorConfig()
    landmarks = np.array([[2.3, 0.0], [0.5, 0.0]])  # the first just outside the hard FoV, the second inside
    agents = np.zeros((6, 2))
    reward, sensed = walk(landmarks, agents, True, np.random.default_rng(0), sensor)
    assert sensed[0] == 0.0 and reward[0] > 1.0  # the soft FoV margin still pays the paper's reward
    assert sensed[1] > 1.0


def test_sensed_information_is_bounded_by_the_reward_only_up_to_the_probit_at_the_boundary():
    """What holds between the two (docs/METHOD.md §4), measuring inside the hard FoV only.

    With the estimates on the truth, a measured landmark has d ≤ 0, so Y gains at
    least (1 − Φ(0)) M whenever Yₛ gains M, hence per landmark and episode
    sensed ≤ reward − 2 log(1 − Φ(0)). The plain "sensed ≤ reward" does not hold: a
    landmark inside the FoV but near its edge gains a full M of sensed information
    and only (1 − Φ(d)) M < M of the paper's. With noisy estimates nothing bounds
    the sensed gain by the reward: a landmark measured while its estimate lies
    outside the FoV gains little reward.
    """
    sensor = SensorConfig()
    rng = np.random.default_rng(7)
    slack = -2 * np.log(1 - probit(0.0, sensor.kappa, sensor.probit_shift))
    measured_any = 0
    for _ in range(50):
        landmarks = rng.uniform(-6, 6, (5, 2))
        agents = np.cumsum(rng.uniform(-2, 2, (10, 2)), axis=0)
        reward, sensed = walk(landmarks, agents, True, rng, sensor)
        assert np.all(sensed <= reward + slack + 1e-12)
        measured_any += int(np.sum(sensed > 0))
    assert measured_any > 20
    # Near the edge: strictly more sensed information than reward.
    reward, sensed = walk(np.array([[1.9, 0.0]]), np.zeros((3, 2)), True, rng, sensor)
    assert sensed[0] > reward[0]
    # Truth inside, estimate far outside: the reward misses what the sensor measured.
    belief = filter_update(np.zeros(2), np.array([[4.5, 0.0]]), np.full((1, 2), 25.0),
                           np.array([[1.9, 0.0]]), np.array([True]), sensor)  # fmt: skip
    step = sensed_update(np.full((1, 2), 25.0), np.array([True]), sensor)
    assert step.gains[0] > 5 * belief.gains[0]
