"""The world flags of the MuJoCo commands (--objects ...), end to end."""

import json

import pytest
import trimesh

from policies.experiments import transfer
from sim.mujoco import assets

LIBRARY_PATHS = [str(assets.library_mesh_path(n)) for n in assets.LANDMARK_LIBRARY]


@pytest.fixture(scope="module")
def episodes_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("episodes") / "episodes.json"
    episodes = [
        {"landmarks": [[1.0, 1.0], [-3.0, 2.0], [4.0, -4.0]], "agent": [0.0, 0.0]},
        {"landmarks": [[-1.0, 0.5], [2.0, 3.0], [-5.0, -5.0]], "agent": [1.0, -1.0]},
    ]
    path.write_text(json.dumps({"configs": {"3": {"horizon": 6, "bound": 8, "episodes": episodes}}}))
    return path


def run_transfer(capsys, episodes_file, out, *extra):
    args = ["--episodes", episodes_file, "--methods", "greedy", "--envs", "mujoco", "--fidelity", "harsh",
            "--out", out, *extra]  # fmt: skip
    rc = transfer.main([str(a) for a in args])
    return rc, capsys.readouterr().err


def test_transfer_eval_with_the_library_as_paths_writes_the_same_results(episodes_file, tmp_path, capsys):
    assert run_transfer(capsys, episodes_file, tmp_path / "names")[0] == 0
    rc, err = run_transfer(capsys, episodes_file, tmp_path / "paths", "--objects", *LIBRARY_PATHS)
    assert rc == 0, err
    assert (tmp_path / "names" / "results.json").read_bytes() == (tmp_path / "paths" / "results.json").read_bytes()
    assert not (tmp_path / "names" / "world.json").exists()
    assert json.loads((tmp_path / "paths" / "world.json").read_text()) == {"objects": LIBRARY_PATHS}


def test_transfer_eval_runs_on_user_meshes_and_refuses_bad_ones(episodes_file, tmp_path, capsys):
    mesh = trimesh.creation.cylinder(radius=0.3, height=0.5)
    mesh.export(str(tmp_path / "drum.obj"))
    # realistic: identical objects under standard GNSS are told apart by position alone, rarely at first sight
    rc, err = run_transfer(capsys, episodes_file, tmp_path / "out", "--objects", tmp_path / "drum.obj",
                           "--fidelity", "realistic")  # fmt: skip
    assert rc == 0, err
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert doc["results"][0]["detections_mean"] > 0
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, err = run_transfer(capsys, episodes_file, tmp_path / "bad", "--objects", empty)
    assert rc == 2 and "holds no mesh file" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()


def test_exploration_eval_takes_objects_in_mujoco_only(tmp_path, capsys):
    from policies.experiments import exploration_eval

    mesh = trimesh.creation.cylinder(radius=0.3, height=0.5)
    mesh.export(str(tmp_path / "drum.obj"))
    out = tmp_path / "out"
    args = [
        "--env",
        "mujoco",
        "--limit",
        "1",
        "--rho",
        "0.2",
        "--fidelity",
        "ideal",
        "--objects",
        tmp_path / "drum.obj",
    ]
    assert exploration_eval.main([str(a) for a in [*args, "--out", out]]) == 0
    assert json.loads((out / "results.json").read_text())["world"] == {"objects": [str(tmp_path / "drum.obj")]}
    rc = exploration_eval.main(["--objects", str(tmp_path / "drum.obj"), "--out", str(tmp_path / "flat")])
    assert rc == 2 and "need --env mujoco" in capsys.readouterr().err
    assert not (tmp_path / "flat").exists()


def test_render_episode_takes_objects(tmp_path):
    from policies.experiments import render_episode

    mesh = trimesh.creation.cylinder(radius=0.3, height=0.5)
    mesh.export(str(tmp_path / "drum.stl"))
    out = tmp_path / "out"
    argv = ["--objects", str(tmp_path / "drum.stl"), "--landmarks", "2", "--no-frames", "--out", str(out)]
    assert render_episode.main(argv) == 0
    assert json.loads((out / "episode.json").read_text())["world"] == {"objects": [str(tmp_path / "drum.stl")]}


@pytest.fixture()
def authored(tmp_path):
    """A scene author_scene wrote: two user meshes, 3 landmarks, 2 distractors of a third mesh."""
    from policies.experiments import author_scene

    trimesh.creation.cylinder(radius=0.3, height=0.5).export(str(tmp_path / "drum.obj"))
    trimesh.creation.box(extents=(0.5, 0.4, 0.4)).export(str(tmp_path / "brick.stl"))
    trimesh.creation.icosphere(radius=0.25).export(str(tmp_path / "ball.ply"))
    out = tmp_path / "scene"
    argv = ["--meshes", str(tmp_path / "drum.obj"), str(tmp_path / "brick.stl"), "--landmarks", "3", "--bound", "6",
            "--distractors", "2", "--distractor-meshes", str(tmp_path / "ball.ply"), "--out", str(out)]  # fmt: skip
    assert author_scene.main(argv) == 0
    return out


def test_an_authored_scene_reads_back_and_its_env_is_the_written_scene(authored):
    import mujoco
    import numpy as np

    from sim.mujoco.authoring import read_scene
    from sim.mujoco.distractors import DistractorConfig
    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

    scene = read_scene(authored)
    assert [p.rsplit("/", 1)[1] for p in scene.objects] == ["drum.stl", "brick.stl"]
    assert scene.n_landmarks == 3 and len(scene.distractors) == 2
    written = mujoco.MjModel.from_xml_path(str(authored / "scene.xml"))
    config = DistractorConfig(2, scene.distractor_objects, scene.distractors, scene.distractor_yaws)
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, objects=scene.objects, distractors=config,
                                        landmark_yaws=scene.yaws, fidelity="ideal")  # fmt: skip
    try:
        env.reset(seed=0, options={"landmarks": [list(p) for p in scene.landmarks]})
        for name in ("landmark_0", "landmark_2", "distractor_1"):
            body = written.body(name)
            mocap = env.model.body_mocapid[env.model.body(name).id]
            assert np.allclose(env.data.mocap_pos[mocap], body.pos, atol=1e-9)
            assert np.allclose(env.data.mocap_quat[mocap], body.quat, atol=1e-6)
        geoms = ("landmark_0_visual", "landmark_1_visual", "distractor_0_visual")
        for g in geoms:
            assert np.allclose(env.model.geom(g).rgba, written.geom(g).rgba)
            assert np.allclose(env.model.mat_rgba[env.model.geom(g).matid], written.mat_rgba[written.geom(g).matid])
    finally:
        env.close()


def test_transfer_eval_runs_in_an_authored_scene(authored, episodes_file, tmp_path, capsys):
    rc, err = run_transfer(capsys, episodes_file, tmp_path / "own", "--scene", authored)
    assert rc == 0, err
    record = json.loads((tmp_path / "own" / "world.json").read_text())
    assert record["scene_layout"] == "scene" and record["distractors"]["count"] == 2
    row = json.loads((tmp_path / "own" / "results.json").read_text())["results"][0]
    assert row["landmarks"] == 3 and len(row["episodes"]) == 2
    args = transfer.build_parser().parse_args(["--episodes", str(episodes_file), "--methods", "greedy", "--scene",
                                               str(authored)])  # fmt: skip
    (job,) = transfer.plan(args)
    scene = json.loads((authored / "world.json").read_text())
    assert [ep["landmarks"] for ep in job.episode_set.episodes] == [scene["landmarks"]] * 2
    assert [ep["agent"] for ep in job.episode_set.episodes] == [[0.0, 0.0], [1.0, -1.0]]  # the file's starts
    rc, err = run_transfer(capsys, episodes_file, tmp_path / "eps", "--scene", authored, "--scene-layout", "episodes")
    assert rc == 0, err
    rc, err = run_transfer(capsys, episodes_file, tmp_path / "n5", "--scene", authored, "--landmarks", "5")
    assert rc == 2 and "holds 3 landmarks" in err and not (tmp_path / "n5").exists()


def test_bad_scene_folders_name_what_to_fix(authored, episodes_file, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "scene.xml").write_text("<mujoco/>")
    cases = [
        (["--scene", other], "was not written by scripts/author_scene.py"),
        (["--scene", tmp_path / "nowhere"], "does not exist"),
        (["--scene", authored, "--objects", "crate"], "--scene brings its own objects"),
    ]
    (authored / "meshes" / "brick.stl").unlink()
    cases.append((["--scene", authored], "mesh meshes/brick.stl is missing"))
    for extra, message in cases:
        rc, err = run_transfer(capsys, episodes_file, tmp_path / "bad", *extra)
        assert rc == 2 and message in err, err
        assert len(err.strip().splitlines()) == 1
        assert not (tmp_path / "bad").exists()
