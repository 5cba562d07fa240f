"""The MuJoCo step's fast forms equal, to the bit, the forms they stand in for (docs/MUJOCO.md, Speed)."""

import math

import numpy as np
import pytest

from perception.association import LandmarkPrediction
from perception.camera import CameraPose, backproject, backproject_pixels, intrinsics_from_fovy
from perception.depth import stereo_depth, valid_depth
from perception.detection import BACKGROUND, _hull_centre, planar_centre
from perception.pose import PoseError
from perception.segmentation import mask_invalid_depth, perturb_boundaries
from sim.mujoco.consistency import _inv, _solve
from sim.mujoco.fidelity import FidelityConfig, SensorFrame, filter_landmark_depth, perceive
from sim.mujoco.flight import NADIR_CAMERA

INTR = intrinsics_from_fovy(math.degrees(2 * math.atan(2 / 6)), 100, 100)
N_LANDMARKS = 5


@pytest.mark.parametrize("preset", ["ideal", "realistic", "paper"])
def test_a_frame_without_landmark_pixels_gives_what_the_whole_chain_gives(preset):
    config = FidelityConfig.preset(preset)
    depth = (6.0 + 0.01 * np.random.default_rng(0).random((100, 100))).astype(np.float32)
    labels = np.full((100, 100), BACKGROUND, dtype=np.int32)
    frame = SensorFrame(depth, labels, None, CameraPose(np.array([0.0, 0.0, 6.0]), NADIR_CAMERA), None, INTR)
    prediction = LandmarkPrediction.independent(np.zeros((N_LANDMARKS, 2)), 1.0)
    error = PoseError(np.zeros(3), np.zeros(3))
    fast_rng, chain_rng = np.random.default_rng(1), np.random.default_rng(1)
    det, fast_depth, fast_labels = perceive(frame, error, prediction, config, fast_rng)
    # The stages the shortcut skips, run by hand: none changes a pixel or draws a number.
    seen = perturb_boundaries(labels, config.boundary, chain_rng)
    noisy = stereo_depth(depth, config.depth, INTR.fx, chain_rng, where=seen != BACKGROUND)
    seen = mask_invalid_depth(seen, valid_depth(noisy))
    if config.depth_filter_px:
        noisy = filter_landmark_depth(noisy, seen, config.depth_filter_px)
    assert fast_depth.dtype == noisy.dtype and fast_depth.tobytes() == noisy.tobytes()
    assert fast_labels.dtype == seen.dtype and np.array_equal(fast_labels, seen)
    assert fast_rng.bit_generator.state == chain_rng.bit_generator.state
    assert not det.detected.any() and not det.pixels.any() and det.pixels.dtype == np.int64
    assert not det.truncated.any() and not det.occluded.any() and not det.centres.any()


def test_the_posteriors_lapack_calls_equal_numpys_wrappers():
    rng = np.random.default_rng(2)
    for _ in range(50):
        a = rng.normal(size=(2, 2))
        s = a @ a.T + np.eye(2) * rng.uniform(1e-8, 1.0)
        b = rng.normal(size=2)
        assert _solve(s, b).tobytes() == np.linalg.solve(s, b).tobytes()
        assert _inv(s).tobytes() == np.linalg.inv(s).tobytes()


def test_pixel_backprojection_equals_backproject_of_the_pixel_centres():
    rng = np.random.default_rng(3)
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    pose = CameraPose(np.array([0.3, -2.0, 6.0]), rotation)
    for count in (0, 1, 7, 300):
        rows, cols = rng.integers(0, 100, count), rng.integers(0, 100, count)
        depth = (5.0 + rng.random(count)).astype(np.float32)
        centres = np.stack([cols + 0.5, rows + 0.5], axis=-1)
        expected = backproject(centres, depth, INTR, pose)
        assert backproject_pixels(rows, cols, depth, INTR, pose).tobytes() == expected.tobytes()


def test_a_remembered_hull_centre_is_the_computed_one_and_a_copy():
    xy = np.random.default_rng(4).random((200, 2))
    first = _hull_centre(xy)
    first[:] = np.nan  # the caller's copy: the remembered centre stays intact
    again = _hull_centre(xy.copy())
    assert again.tobytes() == planar_centre(xy).tobytes()
