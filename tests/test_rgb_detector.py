"""The RGB detector: foreground, blobs, gated Hungarian association, and a rendered scene."""

import math

import cv2
import numpy as np
import pytest

from perception.camera import CameraPose, intrinsics_from_fovy, project
from perception.detection import BACKGROUND, detect_landmarks
from perception.rgb_detector import (
    RGBDetectorConfig,
    associate,
    detect_rgb,
    find_blobs,
    foreground_mask,
)
from sim.mujoco.flight import NADIR_CAMERA

INTR = intrinsics_from_fovy(math.degrees(2 * math.atan(2 / 6)), 100, 100)
GRASS = ((99, 120, 85), (92, 112, 79))
LAYOUT = np.array([[-1.1, -1.0], [1.0, -1.1], [1.1, 1.0], [-1.0, 1.1], [0.0, 0.0]])
"""Five landmarks, all fully inside the 4 m × 4 m footprint of a camera at (0.2, −0.1, 6)."""
CAMERA_XY = (0.2, -0.1)


def _checker():
    img = np.zeros((100, 100, 3), np.uint8)
    rows, cols = np.mgrid[0:100, 0:100]
    tile = ((rows // 25) + (cols // 25)) % 2
    img[tile == 0], img[tile == 1] = GRASS
    return img


def test_associate_is_gated_and_one_to_one():
    blobs = np.array([[10.0, 10.0], [50.0, 50.0], [90.0, 12.0], [54.0, 46.0]])
    pred = np.array([[51.0, 49.0], [11.0, 9.0], [30.0, 80.0]])
    # blob 3 is within landmark 0's gate too, but blob 1 is nearer; blob 2 and landmark 2 are outside every gate
    assert list(associate(blobs, pred, 5.0)) == [1, 0, -1, -1]
    assert associate(np.empty((0, 2)), pred, 5.0).shape == (0,)
    assert list(associate(blobs, np.array([[np.nan, np.nan]]), 5.0)) == [-1] * 4
    # per-landmark gates
    ids = associate(np.array([[0.0, 0.0]]), np.array([[20.0, 0.0]]), np.array([25.0]))
    assert list(ids) == [0]


def test_swapped_estimates_are_resolved_by_the_assignment():
    blobs = np.array([[20.0, 20.0], [30.0, 20.0]])
    pred = np.array([[28.0, 20.0], [22.0, 20.0]])  # landmark 0 predicted near blob 1
    assert list(associate(blobs, pred, 50.0)) == [1, 0]


def test_foreground_and_blob_limits_on_a_synthetic_image():
    img = _checker()
    cv2.circle(img, (30, 30), 6, (108, 108, 102), -1)  # grey rock: chroma only
    cv2.circle(img, (70, 70), 6, (51, 51, 51), -1)  # black tyre: brightness
    cv2.circle(img, (70, 25), 6, (92, 175, 115), -1)  # green bucket on grass
    img[90, 10] = (255, 255, 255)  # a speck
    cfg = RGBDetectorConfig(rgb_noise_std=0.0)
    mask = foreground_mask(img, cfg)
    assert mask[30, 30] and mask[70, 70] and mask[25, 70]
    assert not mask[np.all(img == GRASS[0], axis=2) | np.all(img == GRASS[1], axis=2)].any()
    blobs = find_blobs(mask, cfg)
    assert len(blobs.areas) == 3  # the speck is opened away
    assert np.allclose(np.sort(blobs.centroids[:, 0]), [30.5, 70.5, 70.5], atol=0.3)
    small = find_blobs(mask, RGBDetectorConfig(min_area_px=200))
    assert len(small.areas) == 0
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        foreground_mask(img[..., 0], cfg)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"chroma_threshold": -0.1}, "chroma_threshold"),
        ({"brightness_ratio": 1.0}, "brightness_ratio"),
        ({"min_area_px": 50, "max_area_px": 10}, "max_area_px"),
        ({"gate_sigmas": float("nan")}, "gate_sigmas"),
        ({"open_iterations": 1.5}, "open_iterations"),
    ],
)
def test_bad_detector_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RGBDetectorConfig(**kwargs)


@pytest.fixture(scope="module")
def rendered():
    """RGB, depth and ground-truth labels of the library objects at :data:`LAYOUT` (rendered once)."""
    import mujoco

    from sim.mujoco import assets as A
    from sim.mujoco.config import SceneConfig
    from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
    from sim.mujoco.scene import build_scene, compile_spec, library_objects

    config = SceneConfig()
    objects = library_objects(A.LANDMARK_LIBRARY[:5])
    yaws = np.array([0.3, 1.2, 0.0, 2.0, 0.7])
    model = compile_spec(build_scene(objects, LAYOUT, config, yaws=yaws))
    data = mujoco.MjData(model)
    quad = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, A.QUADROTOR_BODY)])
    data.mocap_pos[quad] = [CAMERA_XY[0], CAMERA_XY[1], config.camera.altitude]
    mujoco.mj_forward(model, data)
    geom_labels = np.full(model.ngeom, BACKGROUND, dtype=np.int32)
    for j in range(len(LAYOUT)):
        geom_labels[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, A.landmark_geom(j))] = j
    cam = camera_id(model, A.DOWN_CAMERA)
    option = groups_option(A.DOWN_CAMERA_GROUPS)
    with OffscreenRenderer(model, 100, 100) as renderer:
        rgb = renderer.rgb(data, cam, 100, 100, option)
        depth, labels = renderer.depth_and_segmentation(data, cam, 100, 100, option, geom_labels)
    pose = CameraPose.from_opengl(data.cam_xpos[cam], data.cam_xmat[cam])
    return rgb, depth, labels, pose


def test_detector_finds_and_associates_rendered_landmarks(rendered):
    rgb, depth, labels, pose = rendered
    assert np.allclose(pose.rotation, NADIR_CAMERA)
    rng = np.random.default_rng(0)
    cfg = RGBDetectorConfig()
    truth = detect_landmarks(depth, labels, INTR, pose, len(LAYOUT))
    assert truth.detected.all()
    for trial in range(5):
        means = LAYOUT + rng.normal(0.0, 0.3, LAYOUT.shape)  # estimates off by σ = 0.3 m
        out = detect_rgb(rgb, means, 0.3, INTR, pose, cfg, rng)
        # ids: each detected blob carries the id of the landmark it shows (ground truth majority)
        for j in range(len(LAYOUT)):
            mine = out == j
            assert mine.any(), f"trial {trial}: landmark {j} not detected"
            ids, counts = np.unique(labels[mine], return_counts=True)
            assert ids[np.argmax(counts)] == j
            iou = (mine & (labels == j)).sum() / (mine | (labels == j)).sum()
            assert iou > 0.8, f"landmark {j}: IoU {iou:.2f}"
        det = detect_landmarks(depth, out, INTR, pose, len(LAYOUT))
        assert det.detected.all()
        err = np.linalg.norm(det.centres - LAYOUT, axis=1)
        assert err.max() < 0.05, err  # within 5 cm of the true planar centres
        assert np.linalg.norm(det.centres - truth.centres, axis=1).max() < 0.05


def test_detector_needs_estimates_within_the_gate(rendered):
    rgb, _, _, pose = rendered
    rng = np.random.default_rng(1)
    cfg = RGBDetectorConfig(gate_min_px=5.0)
    far = LAYOUT + np.array([1.0, 0.0])  # 1 m = 25 px off, gate 3 σ = 3 · 0.05 m ≈ 4 px
    out = detect_rgb(rgb, far, 0.05, INTR, pose, cfg, rng)
    assert not (out != BACKGROUND).any()
    uv, _ = project(np.c_[LAYOUT, np.zeros(5)], INTR, pose)
    assert np.all((uv > 0) & (uv < 100))
    # no estimates at all: nothing is associated
    assert (detect_rgb(rgb, np.empty((0, 2)), 0.3, INTR, pose, cfg, rng) == BACKGROUND).all()
