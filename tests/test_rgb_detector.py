"""The RGB detector: foreground, blobs, association (tests/test_association.py), and a rendered scene."""

import math

import cv2
import numpy as np
import pytest

from perception.association import LandmarkPrediction
from perception.camera import CameraPose, intrinsics_from_fovy, project
from perception.detection import BACKGROUND, detect_landmarks
from perception.rgb_detector import (
    RGBDetectorConfig,
    detect_rgb,
    expected_chromaticity,
    find_blobs,
    foreground_mask,
)
from sim.mujoco import assets
from sim.mujoco.flight import NADIR_CAMERA

INTR = intrinsics_from_fovy(math.degrees(2 * math.atan(2 / 6)), 100, 100)
GRASS = ((99, 120, 85), (92, 112, 79))
LAYOUT = np.array([[-1.1, -1.0], [1.0, -1.1], [1.1, 1.0], [-1.0, 1.1], [0.0, 0.0]])
"""Five landmarks, all fully inside the 4 m × 4 m footprint of a camera at (0.2, −0.1, 6)."""
CAMERA_XY = (0.2, -0.1)
OBJECTS = assets.LANDMARK_LIBRARY[:5]
RGBA = [assets.LANDMARK_RGBA[name] for name in OBJECTS]
"""The rendered scene's objects and their material colours."""


def _checker():
    img = np.zeros((100, 100, 3), np.uint8)
    rows, cols = np.mgrid[0:100, 0:100]
    tile = ((rows // 25) + (cols // 25)) % 2
    img[tile == 0], img[tile == 1] = GRASS
    return img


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
        ({"rgb_noise_std": float("nan")}, "rgb_noise_std"),
        ({"rendered_saturation": 0.0}, "rendered_saturation"),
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

    from sim.mujoco.config import SceneConfig
    from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
    from sim.mujoco.scene import build_scene, compile_spec, library_objects

    config = SceneConfig()
    objects = library_objects(OBJECTS)
    yaws = np.array([0.3, 1.2, 0.0, 2.0, 0.7])
    model = compile_spec(build_scene(objects, LAYOUT, config, yaws=yaws))
    data = mujoco.MjData(model)
    quad = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, assets.QUADROTOR_BODY)])
    data.mocap_pos[quad] = [CAMERA_XY[0], CAMERA_XY[1], config.camera.altitude]
    mujoco.mj_forward(model, data)
    geom_labels = np.full(model.ngeom, BACKGROUND, dtype=np.int32)
    for j in range(len(LAYOUT)):
        geom_labels[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, assets.landmark_geom(j))] = j
    cam = camera_id(model, assets.DOWN_CAMERA)
    option = groups_option(assets.DOWN_CAMERA_GROUPS)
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
        prediction = LandmarkPrediction.independent(means, 0.3)
        if trial % 2:  # told what the objects look like
            prediction = prediction._replace(chroma=expected_chromaticity(np.array(RGBA), cfg))
        out = detect_rgb(rgb, prediction, INTR, pose, cfg, rng)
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
    cfg = RGBDetectorConfig()
    far = LAYOUT + np.array([1.0, 0.0])  # 1 m off; σ 0.05 m and the centroid's 0.2 m put it outside the gate
    out = detect_rgb(rgb, LandmarkPrediction.independent(far, 0.05), INTR, pose, cfg, rng)
    assert not (out != BACKGROUND).any()
    uv, _ = project(np.c_[LAYOUT, np.zeros(5)], INTR, pose)
    assert np.all((uv > 0) & (uv < 100))
    # no estimates at all: nothing is associated
    none = LandmarkPrediction.independent(np.empty((0, 2)), 0.3)
    assert (detect_rgb(rgb, none, INTR, pose, cfg, rng) == BACKGROUND).all()


def test_colour_tells_apart_landmarks_a_shared_bias_swaps(rendered):
    # Every estimate off by the same 1.6 m (a navigation bias the prediction does not know of): by
    # position alone blobs land on the wrong landmarks or none; told the colours, each finds its own.
    rgb, _, labels, pose = rendered
    cfg = RGBDetectorConfig()
    shifted = LandmarkPrediction.independent(LAYOUT + [1.6, 0.0], 1.0, bias_std=1.0)
    blind = detect_rgb(rgb, shifted, INTR, pose, cfg, np.random.default_rng(3))
    seen = detect_rgb(rgb, shifted._replace(chroma=expected_chromaticity(np.array(RGBA), cfg)), INTR, pose, cfg,
                      np.random.default_rng(3))  # fmt: skip

    def verdicts(out):
        """Per landmark: None where nothing was given to it, else whether its pixels are its own."""
        return [None if not (out == j).any()
                else bool(np.bincount(labels[(out == j) & (labels >= 0)], minlength=5).argmax() == j)
                for j in range(len(LAYOUT))]  # fmt: skip

    right = verdicts(seen)
    assert right[:3] == [True, True, True]  # crate, barrel, cone: colours of their own
    assert False not in right  # the two greys (rock, tyre) may stay unmeasured, never swapped
    blind_right = [v is True for v in verdicts(blind)]
    assert sum(blind_right) < sum(v is True for v in right)


def _render_two(gap: float):
    """RGB of two crates ``gap`` metres apart (centre to centre) under the camera, their silhouettes, the pose."""
    import mujoco

    from sim.mujoco.config import SceneConfig
    from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
    from sim.mujoco.scene import build_scene, compile_spec, library_objects
    from sim.mujoco.silhouettes import landmark_silhouettes

    config = SceneConfig()
    layout = np.array([[-gap / 2, 0.3], [gap / 2, 0.3]])
    model = compile_spec(build_scene(library_objects(["crate"]), layout, config, yaws=np.zeros(2)))
    data = mujoco.MjData(model)
    quad = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, assets.QUADROTOR_BODY)])
    data.mocap_pos[quad] = [0.0, 0.0, config.camera.altitude]
    mujoco.mj_forward(model, data)
    cam = camera_id(model, assets.DOWN_CAMERA)
    with OffscreenRenderer(model, 100, 100) as renderer:
        rgb = renderer.rgb(data, cam, 100, 100, groups_option(assets.DOWN_CAMERA_GROUPS))
    pose = CameraPose.from_opengl(data.cam_xpos[cam], data.cam_xmat[cam])
    return layout, rgb, landmark_silhouettes(model, 2, config.camera), pose


def test_the_silhouette_bound_of_a_box_is_its_projected_lid():
    _, _, silhouettes, _ = _render_two(3.0)
    side = 0.54 * INTR.fx / (6.0 - 0.46)  # the crate's 0.54 m lid, 0.46 m up, seen from 6 m straight above
    assert silhouettes.pixels[:, 0] == pytest.approx(side**2, rel=0.06)
    assert np.all(silhouettes.pixels[0, 1:] >= silhouettes.pixels[0, 0])  # off the nadir its sides show too
    assert np.all(np.diff(silhouettes.radii) > 0)


def test_a_blob_of_two_touching_objects_is_not_measured():
    cfg = RGBDetectorConfig(rgb_noise_std=0.0)
    rng = np.random.default_rng(0)
    for gap, merged in ((0.56, True), (1.6, False)):
        layout, rgb, silhouettes, pose = _render_two(gap)
        blobs = find_blobs(foreground_mask(rgb, cfg), cfg)
        assert len(blobs.areas) == (1 if merged else 2)
        # Landmark 1 expected well away: only landmark 0 can take a blob between the two.
        prediction = LandmarkPrediction.independent(layout + [[0.0, 0.0], [0.0, 3.0 if merged else 0.0]], 0.1)
        told = detect_rgb(rgb, prediction._replace(silhouettes=silhouettes), INTR, pose, cfg, rng)
        blind = detect_rgb(rgb, prediction, INTR, pose, cfg, rng)
        if merged:  # not told the sizes, one of the two gets the merged blob and its centre lies between them
            assert (told == BACKGROUND).all()
            assert len(np.unique(blind[blind != BACKGROUND])) == 1
        else:
            assert np.array_equal(told, blind) and set(np.unique(told)) == {BACKGROUND, 0, 1}


def test_bad_silhouette_ratio():
    with pytest.raises(ValueError, match="max_silhouette_ratio"):
        RGBDetectorConfig(max_silhouette_ratio=0.0)
