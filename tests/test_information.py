"""Kalman, information and log-det functions against full-matrix references."""

import numpy as np
import pytest
from scipy.linalg import block_diag

from sim.config import SensorConfig
from sim.fov import soft_visibility
from sim.information import (
    filter_update,
    information_update,
    kalman_mean_update,
    log_det,
    log_det_gain,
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


def test_information_stays_symmetric_positive_definite():
    sensor = SensorConfig()
    rng = np.random.default_rng(5)
    mean = rng.uniform(-5, 5, (8, 2))
    info = np.full((8, 2), 0.5)
    for _ in range(30):
        agent = rng.uniform(-5, 5, 2)
        measured = rng.random(8) < 0.5
        out = filter_update(agent, mean, info, mean + rng.normal(0, 0.5, (8, 2)), measured, sensor)
        assert np.all(out.info >= info)
        mean, info = out.mean, out.info
        full = full_matrix(info)
        np.testing.assert_array_equal(full, full.T)
        assert np.all(np.linalg.eigvalsh(full) > 0)
