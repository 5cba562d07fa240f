import math

import numpy as np
import pytest

from sim.config import SensorConfig
from sim.exploration import (
    MapConfig,
    coverage,
    estimate_occupancy,
    map_error,
    map_image,
    map_information_update,
    map_kalman_update,
    map_log_det_gain,
    rasterize,
    sample_obstacles,
    tile_centres,
    tile_visibility,
    tiles_in_fov,
    unflatten_map,
    validate_obstacles,
)


def test_tile_centres_row_major_y():
    cfg = MapConfig(size=4.0, tile=2.0)
    c = tile_centres(cfg)
    assert c.shape == (4, 2)
    np.testing.assert_allclose(c, [[1, 1], [3, 1], [1, 3], [3, 3]])
    assert MapConfig().shape == (30, 30) and MapConfig().n_tiles == 900


@pytest.mark.parametrize("tile", [0.0, -1.0, float("nan")])
def test_tile_size_must_be_positive(tile):
    with pytest.raises(ValueError, match="tile size"):
        MapConfig(tile=tile)


def test_tile_must_divide_area():
    with pytest.raises(ValueError, match="whole number"):
        MapConfig(size=30.0, tile=0.7)


def _brute_force_visibility(agent, centres, sensor):
    out = []
    for px, py in centres:
        d = math.hypot(px - agent[0], py - agent[1]) - sensor.fov_size
        phi = 0.5 * (1.0 + math.erf(d / (math.sqrt(2) * sensor.kappa) - sensor.probit_shift))
        out.append(1.0 - phi)
    return np.array(out)


def test_map_information_update_matches_brute_force_loop():
    cfg, sensor = MapConfig(size=10.0), SensorConfig()
    centres = tile_centres(cfg)
    rng = np.random.default_rng(0)
    info = np.full(cfg.n_tiles, cfg.prior_info)
    for agent in rng.uniform(0, 10, size=(5, 2)):
        xi = tile_visibility(agent, centres, sensor)
        np.testing.assert_allclose(xi, _brute_force_visibility(agent, centres, sensor), atol=1e-12)
        new = map_information_update(info, xi, cfg.sigma)
        expected, gain = info.copy(), 0.0
        for j in range(cfg.n_tiles):
            expected[j] = info[j] + xi[j] / cfg.sigma**2
            gain += math.log(expected[j] / info[j])
        np.testing.assert_allclose(new, expected, rtol=1e-12)
        assert map_log_det_gain(info, new) == pytest.approx(gain, rel=1e-10)
        info = new


def test_map_kalman_update_matches_scalar_filter():
    mean, p = np.array([0.0, 0.5, -0.2]), np.array([1.0, 5.0, 2.0])
    z, measured = np.array([1.3, -0.7, 9.0]), np.array([True, True, False])
    new_mean, new_p = map_kalman_update(mean, p, z, measured, 0.5)
    for j in range(3):
        if measured[j]:
            k = (1 / 0.25) / (p[j] + 1 / 0.25)
            assert new_mean[j] == pytest.approx(mean[j] + k * (z[j] - mean[j]))
            assert new_p[j] == pytest.approx(p[j] + 4.0)
        else:
            assert new_mean[j] == mean[j] and new_p[j] == p[j]


def test_batched_map_functions_broadcast():
    cfg, sensor = MapConfig(size=6.0), SensorConfig()
    agents = np.array([[1.0, 1.0], [4.0, 5.0]])
    xi = tile_visibility(agents, tile_centres(cfg), sensor)
    assert xi.shape == (2, 36)
    for i in range(2):
        np.testing.assert_allclose(xi[i], tile_visibility(agents[i], tile_centres(cfg), sensor))
    seen = tiles_in_fov(agents, tile_centres(cfg), sensor)
    assert seen.shape == (2, 36) and seen[0, 0] and not seen[0, -1]


def test_coverage_and_map_error_hand_made():
    occupancy = np.array([1, -1, -1, 1])
    count = np.array([2, 1, 0, 0])
    mean = np.array([0.8, 0.3, 0.0, 0.0])  # tile 1 measured but misread as occupied
    est = estimate_occupancy(mean, count)
    np.testing.assert_array_equal(est, [1, 1, 0, 0])
    assert coverage(count) == 0.5
    # All tiles, unknown read as free: tile 1 wrong, tile 3 (occupied, unknown) wrong.
    assert map_error(est, occupancy) == 0.5
    # Measured tiles only: 1 of 2 wrong.
    assert map_error(est, occupancy, observed_only=True) == 0.5
    assert map_error(np.zeros(4), occupancy, observed_only=True) == 0.0
    assert map_error(np.array([1, -1, -1, 1]), occupancy) == 0.0


def test_rasterize_and_validate_obstacles():
    cfg = MapConfig(size=4.0)
    occ = rasterize(np.array([[0.0, 0.0, 2.0, 1.0]]), cfg).reshape(4, 4)
    expected = -np.ones((4, 4))
    expected[0, :2] = 1
    np.testing.assert_array_equal(occ, expected)
    assert validate_obstacles([], cfg).shape == (0, 4)
    with pytest.raises(ValueError, match="outside the area"):
        validate_obstacles([[3.0, 3.0, 5.0, 4.0]], cfg)
    with pytest.raises(ValueError, match="x1 > x0"):
        validate_obstacles([[2.0, 0.0, 1.0, 1.0]], cfg)
    with pytest.raises(ValueError, match="rectangles"):
        validate_obstacles([[0.0, 0.0, 1.0]], cfg)


def test_sampled_obstacles_lie_in_the_area_on_tiles():
    cfg = MapConfig()
    rng = np.random.default_rng(1)
    for _ in range(50):
        rects = sample_obstacles(rng, cfg)
        assert cfg.blocks[0] <= len(rects) <= cfg.blocks[1]
        validate_obstacles(rects, cfg)
        sides = rects[:, 2:] - rects[:, :2]
        assert np.all((sides >= cfg.block_tiles[0]) & (sides <= cfg.block_tiles[1]))
        np.testing.assert_array_equal(rects, np.round(rects))


def test_map_image_normalization():
    cfg = MapConfig(size=3.0)
    xi = np.linspace(0, 1, 9)
    info = np.full(9, cfg.prior_info)
    info[0] = cfg.info_limit(15)
    img = map_image(xi, info, cfg, 15)
    assert img.dtype == np.float32 and img.shape == (18,)
    full = unflatten_map(img, cfg.shape)
    np.testing.assert_allclose(full[0].ravel(), xi, rtol=1e-6)
    assert full[1, 0, 0] == pytest.approx(1.0) and np.all(full[1].ravel()[1:] == 0.0)
