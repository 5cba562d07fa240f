"""The soft FoV against brute-force references written independently here."""

import math

import numpy as np
import pytest

from sim.config import SensorConfig
from sim.fov import in_fov, probit, sdf_disc, sdf_square, signed_distance, soft_visibility


def brute_probit(d, kappa, shift=2.0):
    return 0.5 * (1.0 + math.erf(d / (math.sqrt(2.0) * kappa) - shift))


def brute_sdf(q, boundary, inside):
    dist = np.min(np.linalg.norm(boundary - q, axis=1))
    return -dist if inside else dist


def disc_boundary(r, k=20000):
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return np.stack([r * np.cos(t), r * np.sin(t)], axis=1)


def square_boundary(a, k=5000):
    s = np.linspace(-a, a, k)
    edges = [np.stack([s, np.full(k, a)], 1), np.stack([s, np.full(k, -a)], 1)]
    edges += [np.stack([np.full(k, a), s], 1), np.stack([np.full(k, -a), s], 1)]
    return np.concatenate(edges)


def test_probit_matches_scalar_erf():
    d = np.linspace(-5, 5, 41)
    for kappa in (0.25, 0.5, 1.0):
        expected = [brute_probit(x, kappa) for x in d]
        np.testing.assert_allclose(probit(d, kappa), expected, rtol=1e-12, atol=1e-15)


def test_probit_paper_values():
    # docs/METHOD.md §2: Φ(0) ≈ 0.0023 and half-point at 2√2 κ outside the boundary.
    assert probit(0.0, 0.5) == pytest.approx(0.5 * (1 + math.erf(-2)), rel=1e-12)
    assert float(probit(0.0, 0.5)) == pytest.approx(0.00234, abs=1e-5)
    assert float(probit(2 * math.sqrt(2) * 0.5, 0.5)) == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("radius", [0.5, 2.0])
def test_disc_sdf_vs_boundary_sampling(radius):
    rng = np.random.default_rng(0)
    q = rng.uniform(-3 * radius, 3 * radius, (200, 2))
    boundary = disc_boundary(radius)
    expected = [brute_sdf(p, boundary, np.hypot(*p) <= radius) for p in q]
    np.testing.assert_allclose(sdf_disc(q, radius), expected, atol=1e-3 * radius)


@pytest.mark.parametrize("half", [0.7, 2.0])
def test_square_sdf_vs_boundary_sampling(half):
    rng = np.random.default_rng(1)
    q = rng.uniform(-3 * half, 3 * half, (200, 2))
    boundary = square_boundary(half)
    expected = [brute_sdf(p, boundary, np.all(np.abs(p) <= half)) for p in q]
    np.testing.assert_allclose(sdf_square(q, half), expected, atol=2e-3 * half)


def test_signed_distance_batches_and_rejects_unknown_shape():
    q = np.random.default_rng(2).normal(size=(4, 3, 5, 2))
    assert signed_distance(q, "disc", 1.0).shape == (4, 3, 5)
    np.testing.assert_array_equal(signed_distance(q, "square", 1.0), sdf_square(q, 1.0))
    with pytest.raises(ValueError, match="disc"):
        signed_distance(q, "hexagon", 1.0)


@pytest.mark.parametrize("shape", ["disc", "square"])
def test_soft_visibility_and_hard_fov_per_point(shape):
    sensor = SensorConfig(fov_shape=shape, fov_size=2.0)
    rng = np.random.default_rng(3)
    agent = rng.uniform(-5, 5, (6, 2))
    points = rng.uniform(-8, 8, (6, 4, 2))
    vis = soft_visibility(agent, points, sensor)
    hard = in_fov(agent, points, sensor)
    boundary = disc_boundary(2.0) if shape == "disc" else square_boundary(2.0)
    for b in range(6):
        for j in range(4):
            q = points[b, j] - agent[b]
            inside = np.hypot(*q) <= 2.0 if shape == "disc" else np.all(np.abs(q) <= 2.0)
            d = brute_sdf(q, boundary, inside)
            assert vis[b, j] == pytest.approx(1 - brute_probit(d, 0.5), abs=2e-3)
            assert hard[b, j] == inside
    assert np.all((vis >= 0) & (vis <= 1))
