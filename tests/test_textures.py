"""Textured meshes keep their appearance; the ground is a checker, flat, noise or an image."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from perception.rgb_detector import chromaticity
from sim.mujoco.catalog import resolve_objects
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.scene import step_warnings

RED, BLUE = (220, 30, 30), (30, 30, 220)


def textured_slab(folder, suffix):
    """A 1.2 m × 1.2 m × 0.3 m slab whose top shows a red left (−x) half and a blue right half."""
    slab = trimesh.creation.box(extents=(1.2, 1.2, 0.3))
    v = slab.vertices
    uv = np.c_[(v[:, 0] + 0.6) / 1.2, (v[:, 1] + 0.6) / 1.2]  # a top-down projection
    image = np.zeros((64, 64, 3), np.uint8)
    image[:, :32], image[:, 32:] = RED, BLUE
    image[:8] = (30, 200, 30)  # the image's top rows: v near 1, the slab's +y edge
    slab.visual = trimesh.visual.TextureVisuals(uv=uv, material=trimesh.visual.material.SimpleMaterial(
        image=Image.fromarray(image)))  # fmt: skip
    path = folder / f"slab{suffix}"
    slab.export(str(path))
    return path


def nadir_rgb(objects, ground="checker"):
    """The downward RGB image of one landmark at the origin, heading 0, under the camera."""
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=1, fidelity="ideal", objects=objects, landmark_yaws=[0.0],
                                        ground=ground)  # fmt: skip
    try:
        assert step_warnings(env.model) == {}
        env.reset(seed=0, options={"landmarks": [[0.0, 0.0]], "agent": [0.0, 0.0]})
        return env.downward_rgb(), env.sensor.colours
    finally:
        env.close()


@pytest.mark.parametrize("suffix", [".glb", ".obj"])
def test_a_textured_mesh_shows_its_texture_colours_at_its_pixels(tmp_path, suffix):
    path = textured_slab(tmp_path, suffix)
    if suffix == ".obj":
        assert (tmp_path / "material.mtl").is_file()  # OBJ + MTL + PNG, as trimesh writes them
    (obj,) = resolve_objects([path])
    assert obj.texture is not None and obj.rgba == (1.0, 1.0, 1.0, 1.0)
    rgb, colours = nadir_rgb([path])
    # 4 cm a pixel: the top spans pixels 35..64; image right = world +x, image up = world +y.
    assert np.abs(rgb[50, 42].astype(int) - RED).max() <= 8
    assert np.abs(rgb[50, 58].astype(int) - BLUE).max() <= 8
    assert rgb[37, 50, 1] > 150 and rgb[62, 50, 1] < 60  # the green band at the +y edge, not at −y
    mean = (np.array(RED) * 28 + np.array(BLUE) * 28 + np.array([30, 200, 30]) * 8) / 64  # the columns' halves
    assert np.allclose(chromaticity(colours[0, :3] * 255.0), (mean[:2] + 1) / (mean + 1).sum(), atol=0.03)


def test_an_untextured_mesh_gets_its_own_colour_or_the_palette(tmp_path):
    coloured = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    coloured.visual.face_colors = [200, 200, 40, 255]
    coloured.export(str(tmp_path / "yellow.ply"))
    trimesh.creation.box(extents=(0.5, 0.5, 0.5)).export(str(tmp_path / "plain.stl"))
    yellow, plain = resolve_objects([tmp_path / "yellow.ply", tmp_path / "plain.stl"])
    assert np.allclose(yellow.rgba, (200 / 255, 200 / 255, 40 / 255, 1.0))
    assert plain.rgba[:3] != (1.0, 1.0, 1.0) and plain.texture is None
    rgb, _ = nadir_rgb([tmp_path / "yellow.ply"])
    r, g, b = rgb[50, 50].astype(int)
    assert r > 1.5 * b and g > 1.5 * b


def test_missing_texture_and_material_files_are_named(tmp_path):
    path = textured_slab(tmp_path, ".obj")
    (tmp_path / "material_0.png").unlink()
    with pytest.raises(ValueError, match=r"texture file .*material_0.png named by .*material.mtl is missing"):
        resolve_objects([path])
    (tmp_path / "material.mtl").unlink()
    with pytest.raises(ValueError, match=r"material file .*material.mtl named by .*slab.obj is missing"):
        resolve_objects([path])


def test_grounds(tmp_path):
    checker, _ = nadir_rgb(["crate"], "checker")
    flat, _ = nadir_rgb(["crate"], "flat")
    corner = (slice(0, 20), slice(None))  # a band 1.2-2 m north of the crate, across a checker edge at x = 0
    assert checker[corner].reshape(-1, 3).std(axis=0).max() > 2.0
    assert flat[corner].reshape(-1, 3).std(axis=0).max() == 0.0
    noise, _ = nadir_rgb(["crate"], "noise")
    assert noise[corner].reshape(-1, 3).std(axis=0).max() > 0.0
    image = np.zeros((32, 32, 3), np.uint8)
    image[:] = (150, 110, 60)  # dry earth
    Image.fromarray(image).save(tmp_path / "earth.png")
    earth, _ = nadir_rgb(["crate"], str(tmp_path / "earth.png"))
    r, g, b = earth[corner].reshape(-1, 3).mean(axis=0)
    assert r > g > b  # the image's colour, not the grass
    with pytest.raises(ValueError, match="ground image .*missing.png does not exist"):
        nadir_rgb(["crate"], str(tmp_path / "missing.png"))
    with pytest.raises(ValueError, match="unknown ground 'lava'"):
        nadir_rgb(["crate"], "lava")


def test_an_authored_scene_keeps_textures_and_its_ground(tmp_path):
    import mujoco

    from policies.experiments import author_scene
    from sim.mujoco import assets
    from sim.mujoco.authoring import read_scene
    from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option

    path = textured_slab(tmp_path, ".glb")
    earth = np.zeros((32, 32, 3), np.uint8)
    earth[:] = (150, 110, 60)
    Image.fromarray(earth).save(tmp_path / "earth.png")
    out = tmp_path / "scene"
    argv = ["--meshes", str(path), "--layout", str(tmp_path / "layout.json"), "--keep-scale", "--ground",
            str(tmp_path / "earth.png"), "--out", str(out)]  # fmt: skip
    (tmp_path / "layout.json").write_text('{"landmarks": [[0.0, 0.0]]}')
    assert author_scene.main(argv) == 0
    assert {"slab.obj", "slab.mtl", "slab.png"} <= {p.name for p in (out / "meshes").iterdir()}
    scene = read_scene(out)
    assert scene.ground == str((out / "ground.png").resolve())
    # The written scene.xml (MuJoCo reads the OBJ and the PNG) and the env built from world.json look the same.
    model = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    data = mujoco.MjData(model)
    body = model.body(assets.landmark_body(0))
    data.mocap_quat[model.body_mocapid[body.id]] = [1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    renderer = OffscreenRenderer(model, 100, 100)
    try:
        written = renderer.rgb(
            data, camera_id(model, assets.DOWN_CAMERA), 100, 100, groups_option(assets.DOWN_CAMERA_GROUPS)
        )
    finally:
        renderer.close()
    env_rgb, _ = nadir_rgb(list(scene.objects), scene.ground)
    for pixel in ((50, 42), (50, 58), (10, 10)):
        assert np.abs(written[pixel].astype(int) - env_rgb[pixel].astype(int)).max() <= 8, pixel
    assert np.abs(env_rgb[50, 42].astype(int) - RED).max() <= 8
    r, g, b = env_rgb[10, 10].astype(int)
    assert r > g > b  # the earth image, not the grass
