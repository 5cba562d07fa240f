"""The world flags of the MuJoCo commands (--objects ...), end to end."""

import json

import pytest
import trimesh

from policies.experiments import transfer
from sim.mujoco import assets as A

LIBRARY_PATHS = [str(A.library_mesh_path(n)) for n in A.LANDMARK_LIBRARY]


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
    rc, err = run_transfer(capsys, episodes_file, tmp_path / "out", "--objects", tmp_path / "drum.obj")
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
    assert rc == 2 and "needs --env mujoco" in capsys.readouterr().err
    assert not (tmp_path / "flat").exists()


def test_render_episode_takes_objects(tmp_path):
    from policies.experiments import render_episode

    mesh = trimesh.creation.cylinder(radius=0.3, height=0.5)
    mesh.export(str(tmp_path / "drum.stl"))
    out = tmp_path / "out"
    argv = ["--objects", str(tmp_path / "drum.stl"), "--landmarks", "2", "--no-frames", "--out", str(out)]
    assert render_episode.main(argv) == 0
    assert json.loads((out / "episode.json").read_text())["world"] == {"objects": [str(tmp_path / "drum.stl")]}
