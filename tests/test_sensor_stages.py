"""Sensor stages against analytic cases: pose errors, stereo depth, boundary errors, the presets."""

import math

import cv2
import numpy as np
import pytest

from perception.association import LandmarkPrediction
from perception.camera import CameraPose, backproject, backproject_pixels, intrinsics_from_fovy
from perception.depth import D435_STEREO, INVALID_DEPTH, StereoDepthConfig, stereo_depth, valid_depth
from perception.detection import BACKGROUND
from perception.pose import (
    CEP_TO_SIGMA,
    RTK_POSE,
    STANDARD_GNSS_POSE,
    PoseError,
    PoseErrorConfig,
    estimated_camera_pose,
    gauss_markov_sequence,
    gauss_markov_step,
    pose_error_init,
    pose_error_step,
    small_rotation,
)
from perception.segmentation import BoundaryErrorConfig, boundary_mask, mask_invalid_depth, perturb_boundaries
from sim.mujoco.fidelity import PRESETS, FidelityConfig, SensorFrame, filter_landmark_depth, perceive
from sim.mujoco.flight import NADIR_CAMERA

INTR = intrinsics_from_fovy(math.degrees(2 * math.atan(2 / 6)), 100, 100)


# -- pose errors ---------------------------------------------------------------------------
def _lag_corr(x, lag):
    return float(np.corrcoef(x[:-lag], x[lag:])[0, 1])


@pytest.mark.parametrize("config", [RTK_POSE, STANDARD_GNSS_POSE], ids=["rtk", "gnss"])
def test_pose_error_stationary_std_and_correlation_time(config):
    rng = np.random.default_rng(0)
    dt, n, chains = 1.0, 4000, 256
    # many chains of the six components at once
    state = config.stds * rng.standard_normal((chains, 6))
    samples = np.empty((n, chains, 6))
    for k in range(n):
        state = gauss_markov_step(state, dt, config.taus, config.stds, rng)
        samples[k] = state
    std = samples.reshape(-1, 6).std(axis=0)
    assert np.allclose(std, config.stds, rtol=0.05)
    for comp, tau in ((0, config.position_tau), (3, config.attitude_tau)):
        lag = int(round(tau / dt))
        corr = np.mean([_lag_corr(samples[:, c, comp], lag) for c in range(chains)])
        assert corr == pytest.approx(math.exp(-1.0), abs=0.05)  # correlation e^-1 at one τ


@pytest.mark.parametrize("config", [RTK_POSE, STANDARD_GNSS_POSE], ids=["rtk", "gnss"])
def test_pose_error_step_keeps_the_stationary_std_and_correlation_time(config):
    """A chain of pose_error_step itself: every component keeps its σ, correlation e^-1 one τ apart."""
    rng = np.random.default_rng(9)
    dt, n = min(config.position_tau, config.attitude_tau) / 4, 60_000
    err = pose_error_init(config, rng)
    samples = np.empty((n, 6))
    for k in range(n):
        err = pose_error_step(err, dt, config, rng)
        samples[k] = np.r_[err.position, err.attitude]
    assert np.allclose(samples.std(axis=0), config.stds, rtol=0.05)
    for comp, tau in ((0, config.position_tau), (2, config.position_tau), (3, config.attitude_tau)):
        assert _lag_corr(samples[:, comp], int(round(tau / dt))) == pytest.approx(math.exp(-1.0), abs=0.05)


def test_gauss_markov_is_exact_for_any_step():
    rng = np.random.default_rng(1)
    x = gauss_markov_sequence(200_000, 0.3, 5.0, 2.0, rng)
    assert x.std() == pytest.approx(2.0, rel=0.03)
    assert _lag_corr(x, 10) == pytest.approx(math.exp(-3.0 / 5.0), abs=0.02)
    # stepping with dt = 0 leaves the state; a long step decorrelates it fully
    state = np.array([1.0, -2.0])
    assert np.array_equal(gauss_markov_step(state, 0.0, 1.0, 1.0, rng), state)
    draws = np.array([gauss_markov_step(np.array([5.0]), 1e3, 1.0, 1.0, rng)[0] for _ in range(4000)])
    assert abs(draws.mean()) < 0.1 and draws.std() == pytest.approx(1.0, rel=0.05)
    with pytest.raises(ValueError, match="tau"):
        gauss_markov_step(state, 1.0, 0.0, 1.0, rng)
    with pytest.raises(ValueError, match="dt"):
        gauss_markov_step(state, -1.0, 1.0, 1.0, rng)


def test_pose_presets_match_their_hardware():
    assert RTK_POSE.horizontal_std == pytest.approx(0.01 / 1.1774, rel=1e-3)  # ZED-F9P: 0.01 m CEP
    assert STANDARD_GNSS_POSE.horizontal_std == pytest.approx(1.5 / 1.1774, rel=1e-3)  # NEO-M9N: 1.5 m CEP
    rng = np.random.default_rng(2)
    xy = rng.normal(0, 1.0, (200_000, 2))
    assert np.median(np.linalg.norm(xy, axis=1)) == pytest.approx(1 / CEP_TO_SIGMA, rel=0.01)


def test_estimated_pose_shifts_backprojection_as_predicted():
    true = CameraPose(np.array([1.0, 2.0, 6.0]), NADIR_CAMERA.copy())
    err = PoseError(np.array([0.3, -0.2, 0.5]), np.radians([0.5, 0.0, 0.0]))
    est = estimated_camera_pose(true, err)
    ground = backproject(np.array([50.0, 50.0]), np.array(6.0), INTR, est)  # the principal point
    # position error moves the point by itself; a roll θ about x turns the optical axis towards +y
    assert ground[0] == pytest.approx(1.3, abs=1e-9)
    assert ground[1] == pytest.approx(2.0 - 0.2 + 6.0 * math.sin(math.radians(0.5)), abs=1e-9)
    # a gimbal: roll/pitch errors do not enter, the heading error does
    gimbal = estimated_camera_pose(true, err, commanded_rotation=NADIR_CAMERA)
    assert np.allclose(gimbal.rotation, NADIR_CAMERA)
    yawed = estimated_camera_pose(true, PoseError(np.zeros(3), np.array([0, 0, 0.01])), NADIR_CAMERA)
    assert np.allclose(yawed.rotation, small_rotation(np.array([0, 0, 0.01])) @ NADIR_CAMERA)


def test_bad_pose_settings():
    with pytest.raises(ValueError, match="horizontal_std"):
        PoseErrorConfig(horizontal_std=-1.0)
    with pytest.raises(ValueError, match="position_tau"):
        PoseErrorConfig(position_tau=0.0)


# -- stereo depth --------------------------------------------------------------------------
@pytest.mark.parametrize("z", [2.0, 4.0, 6.0])
def test_depth_noise_std_on_a_plane(z):
    cfg = StereoDepthConfig()
    rng = np.random.default_rng(3)
    plane = np.full((100, 100), z, dtype=np.float32)
    noisy = np.stack([stereo_depth(plane, cfg, INTR.fx, rng) for _ in range(20)])
    expected = z * z * 0.08 / (INTR.fx * 0.050)
    assert noisy.std() == pytest.approx(expected, rel=0.03)
    assert abs(noisy.mean() - z) < 4 * expected / math.sqrt(noisy.size)
    assert cfg.std_at(z, INTR.fx) == pytest.approx(expected)


def test_depth_focal_length_and_d435_datasheet():
    assert INTR.fx == pytest.approx(150.0)  # 50 px / tan(18.43°)
    at_6m = D435_STEREO.std_at(6.0, INTR.fx)
    assert at_6m == pytest.approx(36 * 0.08 / 7.5)
    # the real D435 (848 px wide, 87° HFOV): under the datasheet's 2% at 2 m
    f_d435 = 424 / math.tan(math.radians(43.5))
    assert D435_STEREO.std_at(2.0, f_d435) / 2.0 < 0.02
    assert StereoDepthConfig(focal_px=447.0).std_at(2.0, INTR.fx) == pytest.approx(4 * 0.08 / (447 * 0.05))


def test_depth_dropout_fraction_and_validity():
    cfg = StereoDepthConfig(dropout=0.1)
    rng = np.random.default_rng(4)
    plane = np.full((100, 100), 6.0, dtype=np.float32)
    frac = np.mean([np.mean(stereo_depth(plane, cfg, INTR.fx, rng) == INVALID_DEPTH) for _ in range(20)])
    assert frac == pytest.approx(0.1, abs=0.005)
    noisy = stereo_depth(plane, cfg, INTR.fx, rng)
    assert np.array_equal(valid_depth(noisy), noisy > 0)
    assert not valid_depth(np.array([0.0, np.nan, -1.0])).any()
    labels = np.zeros((100, 100), dtype=np.int32)
    assert np.array_equal(mask_invalid_depth(labels, valid_depth(noisy)) == BACKGROUND, noisy == INVALID_DEPTH)


def test_depth_is_reproducible_under_a_seed():
    plane = np.full((10, 10), 3.0, dtype=np.float32)
    a = stereo_depth(plane, D435_STEREO, 150.0, np.random.default_rng(7))
    b = stereo_depth(plane, D435_STEREO, 150.0, np.random.default_rng(7))
    assert np.array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"subpixel_std": -0.1}, "subpixel_std"),
        ({"dropout": 1.0}, "dropout"),
        ({"dropout": -0.1}, "dropout"),
        ({"baseline": 0.0}, "baseline"),
        ({"focal_px": 0.0}, "focal_px"),
        ({"constant_std": float("inf")}, "constant_std"),
    ],
)
def test_bad_depth_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        StereoDepthConfig(**kwargs)


# -- boundary errors -----------------------------------------------------------------------
def _scene_labels():
    labels = np.full((100, 100), BACKGROUND, dtype=np.int32)
    cv2.circle(labels, (30, 30), 12, 0, -1)
    cv2.rectangle(labels, (55, 20), (80, 45), 1, -1)
    cv2.circle(labels, (45, 70), 15, 2, -1)
    cv2.circle(labels, (60, 75), 10, 3, -1)  # touches landmark 2
    return labels


@pytest.mark.parametrize("cfg", [BoundaryErrorConfig(), BoundaryErrorConfig(max_shift_px=2, flip_probability=0.5)])
def test_boundary_errors_change_only_boundary_pixels(cfg):
    labels = _scene_labels()
    edge = boundary_mask(labels)
    dist = cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L1, 3)  # 4-connected steps to an edge pixel
    far = dist > cfg.max_shift_px + 1
    rng = np.random.default_rng(5)
    changed_any = False
    for _ in range(50):
        out = perturb_boundaries(labels, cfg, rng)
        changed = out != labels
        changed_any |= changed.any()
        assert not (changed & far).any()
        assert set(np.unique(out)) <= set(np.unique(labels))
    assert changed_any


def test_boundary_shift_erodes_and_dilates_by_whole_pixels():
    labels = np.full((40, 40), BACKGROUND, dtype=np.int32)
    labels[10:30, 10:30] = 0
    cfg = BoundaryErrorConfig(max_shift_px=2, flip_probability=0.0)
    areas = set()
    rng = np.random.default_rng(6)
    for _ in range(40):
        areas.add(int((perturb_boundaries(labels, cfg, rng) == 0).sum()))
    # a 20×20 square under a 3×3 cross: eroded 16², 18²; dilated by 1 and 2 (cross corners cut)
    assert areas == {16 * 16, 18 * 18, 400, 22 * 22 - 4, 24 * 24 - 4 * 3}


def test_dilation_never_takes_another_landmarks_pixels():
    labels = _scene_labels()
    cfg = BoundaryErrorConfig(max_shift_px=3, flip_probability=0.0)
    rng = np.random.default_rng(8)
    for _ in range(30):
        out = perturb_boundaries(labels, cfg, rng)
        fg = labels != BACKGROUND
        assert np.all((out[fg] == labels[fg]) | (out[fg] == BACKGROUND))


def test_no_boundary_errors_is_the_identity_and_bad_settings_fail():
    labels = _scene_labels()
    out = perturb_boundaries(labels, BoundaryErrorConfig(0, 0.0), np.random.default_rng(0))
    assert np.array_equal(out, labels)
    with pytest.raises(ValueError, match="max_shift_px"):
        BoundaryErrorConfig(max_shift_px=-1)
    with pytest.raises(ValueError, match="flip_probability"):
        BoundaryErrorConfig(flip_probability=1.5)


# -- presets and the chain -----------------------------------------------------------------
def test_presets_and_their_errors():
    for name in PRESETS:
        cfg = FidelityConfig.preset(name)
        assert cfg.name == name
    ideal, paper, realistic, harsh = (FidelityConfig.preset(n) for n in PRESETS)
    # Each preset errs more than the one before it: in the variance it reports and in the pose error it draws.
    v = [c.measurement_variance(np.array([200]), 6.0, INTR.fx, 1.5)[0] for c in (ideal, realistic, harsh)]
    assert v[0] < v[1] < v[2]
    assert not ideal.pose.enabled and realistic.pose.enabled and harsh.pose.enabled
    rng = np.random.default_rng(4)
    drift = [np.std([pose_error_init(c.pose, rng).position[:2] for _ in range(500)]) for c in (realistic, harsh)]
    assert drift[0] < drift[1]
    with pytest.raises(ValueError, match=r"choose from \['ideal', 'paper', 'realistic', 'harsh'\]"):
        FidelityConfig.preset("perfect")
    with pytest.raises(ValueError, match=r"choose from \['ground_truth', 'rgb_detector'\]"):
        FidelityConfig(segmentation="yolo")
    with pytest.raises(ValueError, match="FidelityConfig.depth"):
        FidelityConfig(depth=0.02)


def test_chain_on_a_synthetic_frame():
    # A flat disc of radius 0.4 m at (0.5, −0.3) on the ground, camera at 6 m over the origin.
    pose = CameraPose(np.array([0.0, 0.0, 6.0]), NADIR_CAMERA.copy())
    rows, cols = np.mgrid[0:100, 0:100]
    ground = backproject_pixels(rows.ravel(), cols.ravel(), np.full(10_000, 6.0), INTR, pose).reshape(100, 100, 3)
    inside = np.hypot(ground[..., 0] - 0.5, ground[..., 1] + 0.3) < 0.4
    labels = np.where(inside, 0, BACKGROUND).astype(np.int32)
    frame = SensorFrame(np.full((100, 100), 6.0, np.float32), labels, None, pose, NADIR_CAMERA.copy(), INTR)
    truth = np.array([[0.5, -0.3]])
    near = LandmarkPrediction.independent(truth, 0.5)
    ideal = FidelityConfig.preset("ideal")
    zero = PoseError(np.zeros(3), np.zeros(3))
    det, _, _ = perceive(frame, zero, near, ideal, np.random.default_rng(0))
    assert det.detected[0] and np.linalg.norm(det.centres[0] - truth[0]) < 0.02
    # the pose's position error moves the centre by itself (the gimbal ignores roll/pitch errors)
    shifted = PoseError(np.array([0.4, -0.1, 0.3]), np.radians([1.0, 1.0, 0.0]))
    det, _, _ = perceive(frame, shifted, near, ideal, np.random.default_rng(0))
    assert np.linalg.norm(det.centres[0] - truth[0] - [0.4, -0.1]) < 0.02
    realistic = FidelityConfig.preset("realistic")
    det, depth, out = perceive(frame, zero, near, realistic, np.random.default_rng(1))
    assert det.detected[0] and np.linalg.norm(det.centres[0] - truth[0]) < 0.1
    assert np.all(out[depth == INVALID_DEPTH] == BACKGROUND)
    harsh = FidelityConfig.preset("harsh")
    with pytest.raises(ValueError, match="RGB"):
        perceive(frame, zero, near, harsh, np.random.default_rng(1))


def test_depth_noise_only_where_asked():
    plane = np.full((50, 50), 6.0, dtype=np.float32)
    where = np.zeros((50, 50), dtype=bool)
    where[10:20, 10:30] = True
    noisy = stereo_depth(plane, StereoDepthConfig(dropout=0.1), INTR.fx, np.random.default_rng(11), where=where)
    assert np.array_equal(noisy[~where], plane[~where])
    assert (noisy[where] != 6.0).all()
    assert (noisy[where] == INVALID_DEPTH).any()


def whole_image_filter(depth, labels, size):
    """filter_landmark_depth's definition: each landmark's box sums over the whole image."""
    out = depth.astype(np.float32).copy()
    valid = valid_depth(depth)
    for j in np.unique(labels[labels != BACKGROUND]):
        mask = ((labels == j) & valid).astype(np.float32)
        total = cv2.boxFilter(out * mask, -1, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT)
        count = cv2.boxFilter(mask, -1, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT)
        sel = mask > 0
        out[sel] = total[sel] / count[sel]
    return out


def test_landmark_depth_filter_equals_its_whole_image_sums_to_the_bit():
    rng = np.random.default_rng(3)
    for trial in range(200):
        labels = np.full((100, 100), BACKGROUND)
        for j in range(int(rng.integers(1, 5))):
            r, c = rng.integers(-5, 95, 2)
            blob = rng.random((int(rng.integers(2, 25)), int(rng.integers(2, 25)))) < 0.85
            rows, cols = np.nonzero(blob)
            keep = (r + rows >= 0) & (r + rows < 100) & (c + cols >= 0) & (c + cols < 100)
            labels[r + rows[keep], c + cols[keep]] = j
        depth = rng.normal(5.5, 0.4, labels.shape).astype(np.float32)
        depth[rng.random(labels.shape) < 0.03] = INVALID_DEPTH
        if trial % 4 == 0:  # depths at float32's floor beside metres
            depth[rng.random(labels.shape) < 0.05] = np.finfo(np.float32).eps
        size = int(rng.choice([3, 5, 7]))
        assert filter_landmark_depth(depth, labels, size).tobytes() == whole_image_filter(depth, labels, size).tobytes()


def test_the_truncation_term_puts_the_normalized_errors_at_one():
    from policies.experiments.variance_calibration import truncation_term

    rng = np.random.default_rng(4)
    base = rng.uniform(1e-4, 2e-3, 400)
    sq = (base + 6e-4) * rng.chisquare(2, 400) / 2  # per-axis squared errors of V = base + 6e-4
    t = truncation_term(sq, base)
    assert np.mean(sq / (base + t)) == pytest.approx(1.0, abs=1e-9)
    assert t > np.mean(sq - base) > 0  # the mean-square match leaves the normalized errors above one
    assert truncation_term(sq * 0.01, base) == 0.0  # errors below the base V: no term
