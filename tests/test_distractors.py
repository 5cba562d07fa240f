"""Distractors: rendered objects that occupy depth but are no landmarks."""

import numpy as np
import pytest
import trimesh

from perception.detection import BACKGROUND
from sim.mujoco.authoring import place_distractors
from sim.mujoco.distractors import DistractorConfig
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.scene import step_warnings


@pytest.fixture()
def slab(tmp_path):
    """A 0.6 × 0.6 × 0.5 m box, as an STL file."""
    path = tmp_path / "slab.stl"
    trimesh.creation.box(extents=(0.6, 0.6, 0.5)).export(str(path))
    return path


def test_a_distractor_is_in_the_depth_image_and_not_in_the_labels(slab):
    config = DistractorConfig(count=1, objects=(str(slab),), positions=((0.0, 0.0),), yaws=(0.0,))
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=1, horizon=2, fidelity="ideal", distractors=config)
    try:
        assert step_warnings(env.model) == {}
        env.reset(seed=0, options={"landmarks": [[9.0, 9.0]], "agent": [0.0, 0.0]})
        depth, labels = env.sensor_images()
        res = env.scene_config.camera.resolution
        centre = depth[res // 2 - 2 : res // 2 + 2, res // 2 - 2 : res // 2 + 2]
        # The box's top, 0.5 m up, under the nadir camera at 6 m; the ground around it at 6 m.
        assert np.allclose(centre, 6.0 - 0.5, atol=1e-3)
        assert depth[2, 2] == pytest.approx(6.0, abs=1e-3)  # depth along the optical axis: the plane's is 6 m
        assert np.all(labels == BACKGROUND)
        _, _, _, _, info = env.step(np.zeros(2))
        assert not env.last_reading.detection.detected.any()
        assert not info["false_association"].any()
    finally:
        env.close()


def test_drawn_distractors_stay_clear_of_the_landmarks_and_keep_the_episode():
    plain = LandmarkLocalizationMuJoCoEnv(n_landmarks=4, horizon=3, fidelity="realistic")
    busy = LandmarkLocalizationMuJoCoEnv(n_landmarks=4, horizon=3, fidelity="realistic", distractors=6)
    try:
        assert step_warnings(busy.model) == {}
        obs_a, _ = plain.reset(seed=5)
        obs_b, _ = busy.reset(seed=5)
        assert np.array_equal(obs_a, obs_b)  # the same episode, distractors drawn from a spawned stream
        d = busy.distractor_positions
        assert d.shape == (6, 2) and np.all(np.abs(d) <= busy.task.bound)
        gaps = np.linalg.norm(d[:, None] - busy.landmarks[None], axis=2)
        assert gaps.min() > 0.6  # two objects' radii apart at least
        again = busy.reset(seed=5)[0], busy.distractor_positions.copy()
        assert np.array_equal(again[1], d)
    finally:
        plain.close()
        busy.close()


def test_too_many_distractors_and_bad_configs_are_refused():
    with pytest.raises(ValueError, match="cannot place 50 distractors"):
        place_distractors(np.random.default_rng(0), 50, 1.0, np.zeros((1, 2)), [0.3], [0.3] * 50)
    with pytest.raises(ValueError, match="integer >= 0"):
        DistractorConfig(count=-1)
    with pytest.raises(ValueError, match="2 finite"):
        DistractorConfig(count=2, positions=((0.0, 0.0),))
    with pytest.raises(ValueError, match="unknown library object 'ghost'"):
        LandmarkLocalizationMuJoCoEnv(n_landmarks=1, distractors=DistractorConfig(count=1, objects=("ghost",)))


def test_colour_keeps_a_blob_of_another_colour_off_a_landmark():
    import math

    from perception.association import LandmarkPrediction
    from perception.camera import CameraPose, intrinsics_from_fovy
    from perception.rgb_detector import RGBDetectorConfig, detect_rgb, expected_chromaticity
    from sim.mujoco.flight import NADIR_CAMERA

    intr = intrinsics_from_fovy(math.degrees(2 * math.atan(2 / 6)), 100, 100)
    pose = CameraPose(np.array([0.0, 0.0, 6.0]), NADIR_CAMERA)
    img = np.zeros((100, 100, 3), np.uint8)
    img[:] = (99, 120, 85)  # grass
    img[44:56, 44:56] = (140, 35, 165)  # a purple distractor right at the estimate
    img[10:22, 10:22] = (158, 107, 56)  # the crate-brown landmark, further off
    cfg = RGBDetectorConfig(rgb_noise_std=0.0, rendered_saturation=1.0)  # flat colours: no shading
    # the estimate, 1.5 m uncertain: the whole view is in its gate
    blind = LandmarkPrediction.independent(np.array([[0.0, 0.0]]), 1.5)
    plain = detect_rgb(img, blind, intr, pose, cfg, np.random.default_rng(0))
    assert plain[15, 15] == BACKGROUND  # by position alone the landmark's own blob is not taken
    told = blind._replace(chroma=expected_chromaticity(np.array([[0.62, 0.42, 0.22, 1.0]]), cfg))
    labels = detect_rgb(img, told, intr, pose, cfg, np.random.default_rng(0))
    assert labels[50, 50] == BACKGROUND and labels[15, 15] == 0


def test_the_rgb_detector_is_told_the_declared_distractors():
    # At harsh the association counts each distractor as clutter of its colour, one per the landmark area.
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=2, fidelity="harsh", distractors=3)
    bare = LandmarkLocalizationMuJoCoEnv(n_landmarks=2, fidelity="harsh")
    try:
        env.reset(seed=0)
        bare.reset(seed=0)
        lookalikes = env.tracking.lookalikes
        assert lookalikes.density == pytest.approx(np.full(3, 1.0 / (2.0 * env.task.bound) ** 2))
        # the default catalog is the landmarks' own: distractor k looks like landmark k
        assert np.allclose(lookalikes.chroma[:2], env.tracking.chroma)
        assert bare._tracking.lookalikes is None
    finally:
        env.close()
        bare.close()
