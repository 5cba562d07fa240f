"""Object catalogs: the MuJoCo envs take mesh files and folders as well as library names."""

import pickle

import numpy as np
import pytest
import trimesh

from sim.mujoco import assets
from sim.mujoco.catalog import resolve_objects
from sim.mujoco.config import SceneConfig
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.fidelity import FidelityConfig
from sim.mujoco.scene import build_scene, compile_spec, library_objects, step_warnings

LIBRARY_PATHS = [str(assets.library_mesh_path(n)) for n in assets.LANDMARK_LIBRARY]


def episode(n=5, horizon=12, fidelity="harsh", seed=3, **kwargs):
    """Observations, rewards and infos of one seeded episode with seeded random actions."""
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=n, horizon=horizon, fidelity=fidelity, **kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(horizon):
            obs, reward, _, _, info = env.step(rng.uniform(-1, 1, 2))
            out.append((obs, reward, info))
        return out, env
    finally:
        env.close()


def box(tmp_path, name, extents, suffix=".obj"):
    """A box mesh of ``extents`` (m), off-centre and above the ground, written to ``tmp_path/name+suffix``."""
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation([3.0, -1.0, 2.0])  # normalization must undo this
    path = tmp_path / f"{name}{suffix}"
    mesh.export(str(path))
    return path


def test_library_given_as_paths_is_the_library():
    assert resolve_objects(LIBRARY_PATHS) == library_objects()
    assert resolve_objects(assets.MESH_DIR) == library_objects(sorted(assets.LANDMARK_LIBRARY))  # a folder: name order


@pytest.mark.parametrize("fidelity", ["ideal", "harsh"])
def test_library_given_as_paths_reproduces_an_episode_bit_for_bit(fidelity):
    by_name, _ = episode(fidelity=fidelity)
    by_path, _ = episode(fidelity=fidelity, objects=LIBRARY_PATHS)
    assert pickle.dumps(by_name) == pickle.dumps(by_path)


def test_user_meshes_compile_step_and_keep_their_own_footprint_and_default_calibration(tmp_path):
    paths = [box(tmp_path, "slab", (1.0, 0.4, 0.3)), box(tmp_path, "cube", (0.5, 0.5, 0.5), ".stl")]
    objects = resolve_objects(paths)
    assert [o.name for o in objects] == ["slab", "cube"]
    assert all(o.calibration is None for o in objects)
    model = compile_spec(build_scene(objects, np.array([[0.0, 0.0], [3.0, 0.0]])))
    assert step_warnings(model) == {}
    _, env = episode(n=2, horizon=3, fidelity="realistic", objects=paths)
    # The slab's planar reach from its centre, averaged over headings: (2/π)(0.5 + 0.2) m.
    assert env.sensor.reach[0] == pytest.approx(2.0 / np.pi * 0.7, abs=2e-3)
    assert env.sensor.reach[1] == pytest.approx(2.0 / np.pi * 0.5, abs=2e-3)
    preset = FidelityConfig.preset("realistic")
    assert env.shared_variance.tolist() == [preset.shared_variance] * 2


def test_a_library_shape_under_another_name_keeps_its_calibration(tmp_path):
    copy = tmp_path / "my_barrel.stl"
    copy.write_bytes(assets.library_mesh_path("barrel").read_bytes())
    (obj,) = resolve_objects([copy])
    assert (obj.name, obj.calibration, obj.rgba) == ("my_barrel", "barrel", assets.LANDMARK_RGBA["barrel"])
    _, env = episode(n=1, horizon=1, fidelity="realistic", objects=[copy])
    assert env.shared_variance[0] == FidelityConfig.preset("realistic").shared_variance_of("barrel")


def test_user_mesh_centre_is_measured_at_ideal(tmp_path):
    path = box(tmp_path, "slab", (0.8, 0.4, 0.3))
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=1, horizon=2, fidelity="ideal", objects=[path])
    try:
        env.reset(seed=0, options={"landmarks": [[0.5, -0.3]], "agent": [0.0, 0.0]})
        _, _, _, _, info = env.step(np.zeros(2))
        det = env.last_reading.detection
        assert det.detected[0]
        assert np.linalg.norm(det.centres[0] - [0.5, -0.3]) < 0.03
    finally:
        env.close()


def test_scaling_and_formats(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=40.0)  # millimetres-like: too big
    for suffix in (".ply", ".glb", ".off"):
        sphere.export(str(tmp_path / f"ball{suffix[1:]}{suffix}"))
    files = sorted(tmp_path.iterdir())
    with pytest.raises(ValueError, match="wider than the camera's 4 m view: give meshes in metres"):
        resolve_objects(files)
    objects = resolve_objects(files, footprint=0.5)
    assert len(objects) == 3 and all(o.mesh is not None for o in objects)
    assert all(float(np.ptp(o.mesh.vertices[:, 0])) == pytest.approx(0.5) for o in objects)
    assert all(o.mesh.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-12) for o in objects)


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        ([], "give at least one landmark object"),
        (["boulder"], "unknown library object 'boulder'"),
        (["missing.obj"], "missing.obj does not exist"),
        ("EMPTY", "holds no mesh file"),
    ],
)
def test_bad_catalogs_name_what_to_fix(tmp_path, entries, message):
    if entries == "EMPTY":
        (tmp_path / "notes.txt").write_text("no meshes here")
        entries = [tmp_path]
    with pytest.raises(ValueError, match=message):
        resolve_objects(entries)


def test_duplicate_names_and_tall_objects_are_refused(tmp_path):
    a = box(tmp_path, "crate", (0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match=r"duplicate object names \['crate'\]"):
        resolve_objects(["crate", a])
    tall = box(tmp_path, "tower", (0.5, 0.5, 7.0))
    with pytest.raises(ValueError, match="as tall as the camera's 6 m altitude"):
        resolve_objects([tall], scene=SceneConfig())


def test_exploration_env_takes_a_catalog(tmp_path):
    from sim.mujoco.exploration_env import JointExplorationMuJoCoEnv

    path = box(tmp_path, "slab", (0.8, 0.4, 0.3))
    env = JointExplorationMuJoCoEnv(fidelity="ideal", objects=[path], ground="flat")
    try:
        env.reset(seed=0)
        env.step(env.action_space.sample())
        names = {env.model.mesh(i).name for i in range(env.model.nmesh)}
        assert "slab" in names and "crate" not in names
        tex = env.model.tex("ground").id
        start, size = env.model.tex_adr[tex], env.model.tex_height[tex] * env.model.tex_width[tex] * 3
        texels = env.model.tex_data[start : start + size].reshape(-1, 3)
        assert np.ptp(texels, axis=0).max() == 0  # one tone: the flat ground, not the checker
    finally:
        env.close()


def test_a_catalog_calibrates_and_the_env_applies_it(tmp_path):
    import json

    from policies.experiments import variance_calibration

    slab = box(tmp_path, "slab", (0.6, 0.4, 0.3), ".stl")
    out = tmp_path / "cal.json"
    argv = ["--fidelity", "realistic", "--objects", str(slab), "crate", "--episodes", "2", "--out", str(out)]
    assert variance_calibration.main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["preset"] == "realistic" and doc["objects"] == [str(slab), "crate"]
    doc["shared_by_object"] = {"slab": 1.25e-4}
    doc["shared_variance"] = 3.5e-4
    out.write_text(json.dumps(doc))
    _, env = episode(n=3, horizon=1, fidelity="realistic", objects=[slab, "crate", "cone"], calibration=str(out))
    preset = FidelityConfig.preset("realistic")
    # slab: the file's own; crate: the library's (not in the file); cone: the library's too.
    assert env.shared_variance.tolist() == pytest.approx([1.25e-4, preset.shared_variance_of("crate"),
                                                  preset.shared_variance_of("cone")])  # fmt: skip
    doc["preset"] = "harsh"
    out.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="is of preset 'harsh', not 'realistic'"):
        LandmarkLocalizationMuJoCoEnv(n_landmarks=1, objects=[slab], calibration=str(out))


def test_each_object_takes_its_own_truncation_term_and_a_catalog_file_adds_its_own(tmp_path):
    import json

    preset = FidelityConfig.preset("harsh")
    _, env = episode(n=6, horizon=1, fidelity="harsh")
    names = [o.calibration for o in env._objects]
    assert env.sensor.truncated_variance.tolist() == [preset.truncated_variance_of(n) for n in names]
    assert preset.truncated_variance_of("barrel") > preset.truncated_variance_of("rock")
    assert preset.truncated_variance_of("bucket") == preset.truncated_variance  # not calibrated alone: pooled
    slab = box(tmp_path, "slab", (0.8, 0.4, 0.3))
    cal = tmp_path / "cal.json"
    doc = {"preset": "harsh", "shared_by_object": {"slab": 1e-4}, "shared_variance": 2e-4,
           "truncated_by_object": {"slab": 3e-3}}  # fmt: skip
    cal.write_text(json.dumps(doc))
    _, env = episode(n=1, horizon=1, fidelity="harsh", objects=[slab], calibration=cal)
    assert env.sensor.truncated_variance.tolist() == [3e-3]
    cal.write_text(json.dumps({**doc, "truncated_by_object": [1, 2]}))
    with pytest.raises(ValueError, match="truncated_by_object"):
        LandmarkLocalizationMuJoCoEnv(n_landmarks=1, fidelity="harsh", objects=[slab], calibration=cal)
    with pytest.raises(ValueError, match="truncated_by_object"):
        FidelityConfig(truncated_by_object=(("barrel", -1.0),))
