"""Perception: camera model, back-projection, detection, noise and calibration (pure numpy)."""

import math

import numpy as np
import pytest

from perception.camera import CameraPose, backproject, intrinsics_from_fovy, pixel_rays, project
from perception.detection import BACKGROUND, DetectionConfig, detect_landmarks, hull_vertices, planar_centre
from perception.measurement_model import MeasurementModel, fit_measurement_model
from perception.noise import DepthNoise, add_depth_noise

ALT = 6.0
FOVY = math.degrees(2 * math.atan(2.0 / ALT))
RES = 100


def downward_pose(x=0.0, y=0.0, alt=ALT):
    # MuJoCo's identity camera frame looks down −z with image up = +y.
    return CameraPose.from_opengl(np.array([x, y, alt]), np.eye(3))


def test_intrinsics_from_fovy_and_footprint():
    intr = intrinsics_from_fovy(FOVY, RES, RES)
    assert intr.fx == pytest.approx(50 / math.tan(math.radians(FOVY) / 2))
    assert intr.cx == intr.cy == 50
    assert intr.footprint_half_extent(ALT) == pytest.approx((2.0, 2.0))
    wide = intrinsics_from_fovy(FOVY, 2 * RES, RES)
    assert wide.footprint_half_extent(ALT) == pytest.approx((4.0, 2.0))


@pytest.mark.parametrize("bad", [(0, 10, 10), (180, 10, 10), (45, 0, 10), (45, 10, -1)])
def test_intrinsics_reject_bad_values(bad):
    with pytest.raises(ValueError):
        intrinsics_from_fovy(*bad)


def test_project_backproject_round_trip():
    rng = np.random.default_rng(0)
    intr = intrinsics_from_fovy(50.0, 64, 48)
    angle = 0.3
    rot = np.array([[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0], [0, 0, 1]])
    pose = CameraPose.from_opengl(np.array([1.0, -2.0, 5.0]), rot)
    points = np.c_[rng.uniform(-1, 3, (200, 2)), rng.uniform(0, 1, 200)]
    uv, depth = project(points, intr, pose)
    assert np.all(depth > 0)
    np.testing.assert_allclose(backproject(uv, depth, intr, pose), points, atol=1e-9)


def test_downward_camera_axes():
    intr = intrinsics_from_fovy(FOVY, RES, RES)
    uv, depth = project(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 2.0, 0.0]]), intr, downward_pose())
    assert depth == pytest.approx([ALT] * 3)
    assert uv[0, 0] > intr.cx and uv[0, 1] == pytest.approx(intr.cy)  # +x is image right
    assert uv[1, 1] < intr.cy  # +y is image up (smaller row)
    assert uv[2] == pytest.approx([RES, 0])  # the footprint corner is the image corner


def test_pixel_rays_hit_footprint():
    intr = intrinsics_from_fovy(FOVY, RES, RES)
    rays = pixel_rays(intr) * ALT
    half_pixel = 2.0 / RES
    assert rays[..., 0].max() == pytest.approx(2.0 - half_pixel)
    assert rays[..., 1].min() == pytest.approx(-2.0 + half_pixel)


def test_planar_centre():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [0.5, 1.5]], dtype=float)
    np.testing.assert_allclose(planar_centre(square), [1, 1])
    # Points piled on one side move the mean but not the hull centroid.
    lopsided = np.r_[square, np.full((50, 2), 0.1)]
    np.testing.assert_allclose(planar_centre(lopsided), [1, 1])
    np.testing.assert_allclose(planar_centre([[0, 0], [2, 2], [4, 4]]), [2, 2])  # collinear
    np.testing.assert_allclose(planar_centre([[3.0, 4.0]]), [3, 4])
    with pytest.raises(ValueError):
        planar_centre(np.zeros((0, 2)))
    with pytest.raises(ValueError):
        planar_centre([[np.nan, 0.0]])


def synthetic_view(boxes, res=RES, alt=ALT):
    """Depth and labels of flat-topped boxes (label, row0, row1, col0, col1, height) over a plane."""
    depth = np.full((res, res), alt, dtype=np.float32)
    seg = np.full((res, res), BACKGROUND, dtype=np.int32)
    for label, r0, r1, c0, c1, height in boxes:
        depth[r0:r1, c0:c1] = alt - height
        seg[r0:r1, c0:c1] = label
    return depth, seg


def test_detect_flat_top_centre_matches_back_projection():
    intr = intrinsics_from_fovy(FOVY, RES, RES)
    pose = downward_pose(3.0, -1.0)
    depth, seg = synthetic_view([(1, 20, 30, 60, 72, 0.5)])
    det = detect_landmarks(depth, seg, intr, pose, 3)
    assert det.detected.tolist() == [False, True, False]
    # Pixel centres of rows 20..29 and cols 60..71 back-projected at depth 5.5.
    centre_uv = np.array([[66.0, 25.0]])
    expected = backproject(centre_uv, np.array([ALT - 0.5]), intr, pose)[0, :2]
    np.testing.assert_allclose(det.centres[1], expected, atol=1e-9)
    assert det.pixels.tolist() == [0, 120, 0]
    assert np.all(np.isfinite(det.centres)) and np.all(det.centres[[0, 2]] == 0)


def test_empty_mask_is_not_detected_and_never_nan():
    intr = intrinsics_from_fovy(FOVY, RES, RES)
    depth, seg = synthetic_view([])
    det = detect_landmarks(depth, seg, intr, downward_pose(), 4)
    assert not det.detected.any()
    assert np.all(det.centres == 0) and det.pixels.tolist() == [0] * 4


def test_min_pixels_truncation_and_occlusion():
    intr = intrinsics_from_fovy(FOVY, RES, RES)
    depth, seg = synthetic_view(
        [
            (0, 10, 12, 10, 12, 0.5),  # 4 pixels: below min_pixels
            (1, 0, 8, 40, 50, 0.5),  # touches the top border: truncated
            (2, 60, 70, 60, 70, 0.3),  # partly hidden by landmark 3, which is taller
            (3, 65, 75, 65, 75, 0.8),
        ]
    )
    det = detect_landmarks(depth, seg, intr, downward_pose(), 4)
    assert det.detected.tolist() == [False, False, False, True]
    assert det.truncated.tolist() == [False, True, False, False]
    assert det.occluded.tolist() == [False, False, True, False]
    lenient = DetectionConfig(min_pixels=1, reject_truncated=False, reject_occluded=False)
    assert detect_landmarks(depth, seg, intr, downward_pose(), 4, lenient).detected.all()


def test_detect_rejects_bad_inputs():
    intr = intrinsics_from_fovy(FOVY, RES, RES)
    depth, seg = synthetic_view([(5, 10, 20, 10, 20, 0.5)])
    with pytest.raises(ValueError, match="segmentation ids"):
        detect_landmarks(depth, seg, intr, downward_pose(), 3)
    with pytest.raises(ValueError, match="must both be"):
        detect_landmarks(depth[:50], seg, intr, downward_pose(), 6)
    with pytest.raises(ValueError):
        DetectionConfig(min_pixels=0)


def test_depth_noise():
    depth = np.full((200, 200), ALT, dtype=np.float32)
    eps = np.random.default_rng(1).standard_normal(depth.shape).astype(np.float32)
    assert add_depth_noise(depth, eps, DepthNoise()) is depth
    noisy = add_depth_noise(depth, eps, DepthNoise(std=0.05))
    assert abs(float(np.std(noisy - depth)) - 0.05) < 0.005
    relative = add_depth_noise(depth, eps, DepthNoise(relative_std=0.01))
    assert abs(float(np.std(relative - depth)) - 0.01 * ALT) < 0.006
    assert np.all(add_depth_noise(depth * 0 + 0.01, eps, DepthNoise(std=1.0)) > 0)
    with pytest.raises(ValueError):
        DepthNoise(std=-0.1)


def test_measurement_model_fit_recovers_coefficients():
    rng = np.random.default_rng(2)
    truth = MeasurementModel(floor=2e-4, noise_coef=5.0, pixel_coef=0.02)
    pixels = rng.integers(20, 400, 20000).astype(float)
    noise = rng.choice([0.0, 0.05, 0.1, 0.2], 20000)
    var = truth.floor + (truth.noise_coef * noise**2 + truth.pixel_coef) / pixels
    exact = fit_measurement_model(pixels, noise, var)
    assert (exact.floor, exact.noise_coef, exact.pixel_coef) == pytest.approx((2e-4, 5.0, 0.02), rel=1e-6)
    sq = var * rng.chisquare(2, var.size) / 2  # mean of the x and y squared errors
    fit = fit_measurement_model(pixels, noise, sq)
    assert (fit.floor, fit.noise_coef, fit.pixel_coef) == pytest.approx((2e-4, 5.0, 0.02), rel=0.35)
    assert truth.variance(np.array([0, 100]), 0.05).shape == (2,)


def test_measurement_model_rejects_bad_values():
    with pytest.raises(ValueError):
        MeasurementModel(floor=0.0)
    with pytest.raises(ValueError):
        MeasurementModel(noise_coef=-1.0)
    with pytest.raises(ValueError):
        fit_measurement_model([10, 20], [0, 0], [1e-4, 1e-4])


def test_footprint_centre_recovers_a_disc_cut_by_the_border():
    from perception.detection import footprint_centre

    rng = np.random.default_rng(0)
    centre, radius = np.array([1.9, 0.3]), 0.4
    pts = centre + radius * np.sqrt(rng.uniform(0, 1, (4000, 1))) * np.c_[np.cos(a := rng.uniform(0, 2 * np.pi, 4000)),
                                                                            np.sin(a)]  # fmt: skip
    visible = pts[pts[:, 0] <= 2.0]  # the image border at x = 2 m cuts the disc
    est = footprint_centre(visible, [np.array([-1.0, 0.0])], radius)
    assert np.linalg.norm(est - centre) < 0.01
    from perception.detection import planar_centre

    assert np.linalg.norm(planar_centre(visible) - centre) > 0.1  # the plain hull centre is biased inwards


def test_hull_vertices_are_convex_hulls_to_the_index():
    from scipy.spatial import ConvexHull, QhullError

    rng = np.random.default_rng(0)
    for i in range(300):
        k = int(rng.integers(3, 300))
        if i % 3 == 0:  # back-projected pixel grids: many collinear and cocircular points
            xy = rng.integers(0, 20, (k, 2)) * 0.04 + rng.normal(0.0, 1e-9, (k, 2))
        elif i % 3 == 1:
            xy = rng.normal(0.0, 1.0, (k, 2))
        else:  # all on a line: Qhull's error in both
            t = rng.uniform(0.0, 1.0, k)
            xy = np.c_[t, 2.0 * t + 1.0]
            with pytest.raises(QhullError):
                hull_vertices(xy)
            continue
        np.testing.assert_array_equal(hull_vertices(xy), ConvexHull(xy).vertices)
