"""Terrain: a height-field ground, objects resting on it, centres still right."""

import numpy as np
import pytest
from PIL import Image

from perception.camera import backproject
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.scene import step_warnings
from sim.mujoco.terrain import TerrainConfig, height_grid, surface_height


@pytest.fixture(scope="module")
def hilly():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=6, horizon=40, fidelity="ideal", terrain=1.0)
    yield env
    env.close()


def test_the_height_field_spans_the_amplitude_and_the_take_off_point_is_at_zero():
    heights = height_grid(TerrainConfig(amplitude=1.0), 80.0)
    assert heights.max() - heights.min() == pytest.approx(2.0)
    assert heights[heights.shape[0] // 2, heights.shape[1] // 2] == 0.0
    assert np.array_equal(heights, height_grid(TerrainConfig(amplitude=1.0), 80.0))  # seeded
    assert not np.array_equal(heights, height_grid(TerrainConfig(amplitude=1.0, seed=1), 80.0))


def test_the_depth_of_bare_terrain_back_projects_onto_the_height_field(hilly):
    assert step_warnings(hilly.model) == {}
    hilly.reset(seed=0, options={"landmarks": [[9.0, 9.0]] * 1 + [[9.0, -9.0], [-9.0, 9.0], [-9.0, -9.0],
                                               [9.0, 0.0], [-9.0, 0.0]], "agent": [2.5, -3.0]})  # fmt: skip
    assert surface_height(hilly.model, hilly._ground_data, np.zeros((1, 2)))[0] == pytest.approx(0.0, abs=1e-6)
    depth, labels = hilly.sensor_images()
    assert np.all(labels == -1)
    res = depth.shape[0]
    v, u = np.mgrid[0:res:7, 0:res:7]
    uv = np.stack([u.ravel() + 0.5, v.ravel() + 0.5], axis=1)
    points = backproject(uv, depth[v.ravel(), u.ravel()], hilly.intrinsics, hilly.camera_pose())
    truth = surface_height(hilly.model, hilly._ground_data, points[:, :2])
    assert np.ptp(points[:, 2]) > 0.05  # the view is not flat
    assert np.abs(points[:, 2] - truth).max() < 0.01


def test_objects_rest_on_the_terrain_and_their_centres_stay_right(hilly):
    errors = []
    for seed in range(2):
        hilly.reset(seed=seed)
        z = hilly.data.mocap_pos[hilly._landmark_mocap][:, 2]
        assert np.allclose(z, hilly.ground_height(hilly.landmarks))
        assert np.ptp(z) > 0.1
        for t in range(24):
            j = t % 6
            target = hilly.landmarks[j] + np.random.default_rng(100 * seed + t).uniform(-1.2, 1.2, 2)
            hilly.step(np.clip((target - hilly.agent) / hilly.task.action_scale, -1, 1))
            det = hilly.last_reading.detection
            whole = det.detected & ~det.truncated & ~det.occluded
            errors += list(np.linalg.norm(det.centres[whole] - hilly.landmarks[whole], axis=1))
    assert len(errors) >= 10
    assert max(errors) < 0.05  # the bound for fully visible objects at ideal, amplitude 1 m


def test_an_image_terrain_and_bad_settings(tmp_path):
    ramp = np.tile(np.linspace(0, 255, 64).astype(np.uint8), (64, 1))  # dark west, bright east
    Image.fromarray(ramp).save(tmp_path / "ramp.png")
    heights = height_grid(TerrainConfig(amplitude=0.5, image=str(tmp_path / "ramp.png")), 10.0)
    assert heights[:, -1].mean() - heights[:, 0].mean() == pytest.approx(1.0, abs=0.05)
    with pytest.raises(ValueError, match="terrain image .*nope.png does not exist"):
        TerrainConfig(amplitude=1.0, image=str(tmp_path / "nope.png"))
    with pytest.raises(ValueError, match="amplitude >= 0"):
        TerrainConfig(amplitude=-1.0)


def test_an_authored_scene_keeps_its_terrain(tmp_path):
    import mujoco

    from policies.experiments import author_scene
    from sim.mujoco import assets
    from sim.mujoco.authoring import read_scene
    from sim.mujoco.distractors import DistractorConfig

    trimesh_box = tmp_path / "box.stl"
    import trimesh

    trimesh.creation.box(extents=(0.5, 0.5, 0.4)).export(str(trimesh_box))
    out = tmp_path / "scene"
    argv = ["--meshes", str(trimesh_box), "--landmarks", "3", "--bound", "8", "--terrain", "1.0", "--distractors", "1",
            "--out", str(out)]  # fmt: skip
    assert author_scene.main(argv) == 0
    scene = read_scene(out)
    assert scene.terrain is not None and scene.terrain.amplitude == 1.0
    written = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    assert written.geom(assets.FLOOR_GEOM).type == mujoco.mjtGeom.mjGEOM_HFIELD
    config = DistractorConfig(1, scene.distractor_objects, scene.distractors, scene.distractor_yaws)
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, objects=list(scene.objects), terrain=scene.terrain,
                                        distractors=config, landmark_yaws=scene.yaws, bound=8.0)  # fmt: skip
    try:
        env.reset(seed=0, options={"landmarks": [list(p) for p in scene.landmarks]})
        for name in (assets.landmark_body(0), assets.landmark_body(2), assets.distractor_body(0)):
            mocap = env.model.body_mocapid[env.model.body(name).id]
            assert np.allclose(env.data.mocap_pos[mocap], written.body(name).pos, atol=1e-6), name
    finally:
        env.close()
