"""MuJoCo scenes, rendering and back-projection accuracy (analytic checks)."""

import contextlib
import io
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

# First: importing sim.mujoco selects the OpenGL backend (MUJOCO_GL) before mujoco loads.
from sim.mujoco.gl import RenderBackendError, gl_context_class, missing_backend_message  # isort: split

import mujoco
import numpy as np
import pytest
import trimesh

from perception.camera import CameraPose, intrinsics_from_fovy
from perception.detection import detect_landmarks
from policies.experiments import author_scene
from sim.io import OUTPUT_MARKER
from sim.mujoco import assets, meshes
from sim.mujoco.asset_library import write_assets
from sim.mujoco.authoring import check_authored_layout, write_scene_files
from sim.mujoco.config import CameraConfig, SceneConfig
from sim.mujoco.meshes import load_mesh, load_user_meshes, mesh_name
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import build_scene, compile_spec, library_objects, step_warnings

ROOT = Path(__file__).resolve().parents[1]
CFG = SceneConfig()
RES = CFG.camera.resolution
ACCURACY = 0.025
"""Back-projected centre of a fully visible object within 2.5 cm of the truth (no depth noise)."""
MEAN_ACCURACY = 0.01
"""Mean centre error of each library object over its poses, metres."""
POSES_PER_OBJECT = 200
"""Random poses per library object in the centre-error test (plus nine fixed ones)."""
IN_VIEW = 1.4
"""Half-side of the square of positions where every library object is fully in view, metres."""


def scene(objects, positions, yaws=None, config=CFG):
    model = compile_spec(build_scene(objects, np.asarray(positions, dtype=float), config, yaws))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def labels_of(model, n):
    labels = np.full(model.ngeom, -1, dtype=np.int32)
    for j in range(n):
        labels[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, assets.landmark_geom(j))] = j
    return labels


def down_view(renderer, model, data, labels):
    return renderer.depth_and_segmentation(
        data, camera_id(model, assets.DOWN_CAMERA), RES, RES, groups_option(assets.DOWN_CAMERA_GROUPS), labels
    )


@pytest.fixture(scope="module")
def library():
    return library_objects()


def test_committed_scene_loads_and_steps_without_warnings():
    model = mujoco.MjModel.from_xml_path(str(assets.ASSETS_DIR / assets.SCENE_FILE))
    assert model.nmocap == len(assets.LANDMARK_LIBRARY) + 1
    assert step_warnings(model) == {}
    robot = mujoco.MjModel.from_xml_path(str(assets.ASSETS_DIR / assets.ROBOT_FILE))
    assert mujoco.mj_name2id(robot, mujoco.mjtObj.mjOBJ_CAMERA, assets.DOWN_CAMERA) >= 0
    assert step_warnings(robot) == {}


def test_committed_assets_are_what_the_generator_writes(tmp_path):
    write_assets(tmp_path)
    written = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    # The twins' calibrations come from their own command (policies.experiments.twin_calibration).
    committed = sorted(
        p.relative_to(assets.ASSETS_DIR)
        for p in assets.ASSETS_DIR.rglob("*")
        if p.is_file() and assets.TWIN_DIR not in p.parents
    )
    assert written == committed
    for rel in written:
        assert (tmp_path / rel).read_bytes() == (assets.ASSETS_DIR / rel).read_bytes(), f"assets/{rel} is stale"


def test_committed_assets_are_small_and_documented():
    total = sum(p.stat().st_size for p in assets.ASSETS_DIR.rglob("*") if p.is_file())
    assert total < 400_000
    readme = (assets.ASSETS_DIR / "README.md").read_text()
    for name in (*assets.LANDMARK_LIBRARY, assets.QUADROTOR_MESH):
        assert f"| {name} |" in readme
        mesh = load_mesh(assets.library_mesh_path(name))
        assert mesh.is_watertight
        assert abs(mesh.bounds[0, 2]) < 1e-6  # base at z = 0
    assert (assets.ASSETS_DIR / "LICENSE").is_file()


def test_in_memory_scene_defaults(library):
    model, _ = scene(library, np.arange(12.0).reshape(6, 2))
    assert step_warnings(model) == {}
    assert model.vis.quality.offsamples == 0
    assert model.vis.quality.shadowsize == 0 and not model.light_castshadow.any()
    assert model.vis.global_.offwidth >= max(RES, CFG.chase_width)
    shadowed = compile_spec(build_scene(library, np.zeros((1, 2)), SceneConfig(shadows=True)))
    assert shadowed.light_castshadow.all()


def test_bare_plane_depth_equals_altitude(library):
    for altitude in (4.0, 6.0, 10.0):
        config = SceneConfig(camera=CameraConfig(altitude=altitude))
        model, data = scene(library[:1], [[60.0, 60.0]], config=config)  # landmark far outside the view
        with OffscreenRenderer(model, RES, RES) as renderer:
            depth, seg = down_view(renderer, model, data, labels_of(model, 1))
        assert depth.shape == (RES, RES) and depth.dtype == np.float32
        np.testing.assert_allclose(depth, altitude, atol=1e-4 * altitude)
        assert np.all(seg == -1)


def test_segmentation_ids_match_landmark_geoms(library):
    positions = np.array([[-1.0, 1.0], [0.0, 1.0], [1.0, 1.0], [-1.0, -1.0], [0.0, -1.0], [1.0, -1.0]])
    model, data = scene(library, positions)
    intr = intrinsics_from_fovy(CFG.camera.fovy_deg, RES, RES)
    with OffscreenRenderer(model, RES, RES) as renderer:
        depth, seg = down_view(renderer, model, data, labels_of(model, 6))
    assert set(np.unique(seg)) == {-1, 0, 1, 2, 3, 4, 5}
    assert seg[0, 0] == seg[-1, -1] == -1
    # Each landmark's pixels lie around the pixel above its position (the tyre has a hole there;
    # perspective pushes tall objects outwards by up to a few pixels).
    for j, (x, y) in enumerate(positions):
        rows, cols = np.nonzero(seg == j)
        expected = np.array([(2.0 - y) / 4.0 * RES, (x + 2.0) / 4.0 * RES])
        assert np.abs(np.array([rows.mean(), cols.mean()]) + 0.5 - expected).max() < 4.0, j
    # Landmark pixels are nearer than the ground; background pixels are the ground.
    assert np.all(depth[seg >= 0] <= CFG.camera.altitude + 1e-4)
    assert depth[seg >= 0].mean() < CFG.camera.altitude - 0.1
    np.testing.assert_allclose(depth[seg == -1], CFG.camera.altitude, atol=1e-3)
    pose = CameraPose.from_opengl(data.cam_xpos[camera_id(model, assets.DOWN_CAMERA)], np.eye(3))
    assert detect_landmarks(depth, seg, intr, pose, 6).detected.all()


def test_back_projected_centre_accuracy_for_every_library_object(library):
    # Six objects x (9 fixed + 200 random) poses, each fully in view, random headings, no depth noise.
    rng = np.random.default_rng(0)
    intr = intrinsics_from_fovy(CFG.camera.fovy_deg, RES, RES)
    fixed = [(0, 0), (1.4, 0), (-1.4, 0), (0, 1.4), (0, -1.4), (1.3, 1.3), (-1.3, 1.3), (1.3, -1.3), (-1.3, -1.3)]
    worst, mean = {}, {}
    for obj in library:
        model, data = scene([obj], np.zeros((1, 2)))
        labels = labels_of(model, 1)
        cid = camera_id(model, assets.DOWN_CAMERA)
        poses = [*fixed, *rng.uniform(-IN_VIEW, IN_VIEW, (POSES_PER_OBJECT, 2))]
        errors = []
        with OffscreenRenderer(model, RES, RES) as renderer:
            for x, y in poses:
                yaw = rng.uniform(0, 2 * np.pi)
                data.mocap_pos[1] = [x, y, 0.0]
                data.mocap_quat[1] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
                mujoco.mj_forward(model, data)
                depth, seg = down_view(renderer, model, data, labels)
                pose = CameraPose.from_opengl(data.cam_xpos[cid], data.cam_xmat[cid])
                det = detect_landmarks(depth, seg, intr, pose, 1)
                assert det.detected[0] and not det.truncated[0], (obj.name, x, y)
                errors.append(np.linalg.norm(det.centres[0] - [x, y]))
        assert len(errors) == POSES_PER_OBJECT + len(fixed)
        worst[obj.name] = max(errors)
        mean[obj.name] = float(np.mean(errors))
    print({k: (round(mean[k] * 1000, 1), round(worst[k] * 1000, 1)) for k in worst}, "mm (mean, max)")
    assert len(worst) == 6
    assert max(worst.values()) < ACCURACY, worst
    assert max(mean.values()) < MEAN_ACCURACY, mean


def test_render_larger_than_buffer_grows_it(library):
    model, data = scene(library[:1], [[0.0, 0.0]])
    with OffscreenRenderer(model, 64, 64) as renderer:
        small = renderer.buffer_size
        big = renderer.rgb(
            data, camera_id(model, assets.CHASE_CAMERA), 1024, 768, groups_option(assets.CHASE_CAMERA_GROUPS)
        )
        assert big.shape == (768, 1024, 3)
        assert renderer.buffer_size[0] >= 1024 and renderer.buffer_size[1] >= 768 >= small[1]
        assert big.std() > 0  # not a blank frame
        depth, _ = down_view(renderer, model, data, labels_of(model, 1))
        assert depth.shape == (RES, RES)
    with pytest.raises(RuntimeError, match="closed"):
        renderer.rgb(data, 0, 8, 8, groups_option(assets.CHASE_CAMERA_GROUPS))


def test_backend_error_names_system_packages():
    message = missing_backend_message("libEGL.so.1: cannot open")
    assert "libegl1" in message and "libosmesa6" in message and "MUJOCO_GL=osmesa" in message
    with pytest.raises(RenderBackendError, match="libosmesa6"):
        gl_context_class(None)


@pytest.mark.parametrize("module", ["policies.experiments.variance_calibration", "sim.mujoco.env", "sim.mujoco.render"])
def test_importing_a_module_selects_the_backend_before_mujoco_loads(module):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = textwrap.dedent(f"""
        import builtins, os, sys
        seen = []
        real_import = builtins.__import__
        def spy(name, *args, **kwargs):
            if name == "mujoco" and "mujoco" not in sys.modules:
                seen.append(os.environ.get("MUJOCO_GL"))
            return real_import(name, *args, **kwargs)
        builtins.__import__ = spy
        import {module}
        print(seen[0], os.environ.get("MUJOCO_GL"))
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    at_import, after = run.stdout.split()
    assert at_import == after == sim_backend()


def test_this_test_module_selects_the_backend_before_mujoco_loads():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = textwrap.dedent(f"""
        import builtins, os, sys
        seen = []
        real_import = builtins.__import__
        def spy(name, *args, **kwargs):
            if name == "mujoco" and "mujoco" not in sys.modules:
                seen.append(os.environ.get("MUJOCO_GL"))
            return real_import(name, *args, **kwargs)
        builtins.__import__ = spy
        sys.path.insert(0, {str(Path(__file__).parent)!r})  # the tests folder, to import this module by name
        import {Path(__file__).stem}
        print(seen[0])
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == [sim_backend()]


def sim_backend():
    from sim.mujoco.gl import BACKENDS, library_available

    return next(b for b in BACKENDS if library_available(b))


def test_missing_osmesa_library_gives_the_documented_message():
    # MUJOCO_GL=osmesa where the OSMesa library is missing (simulated where it is installed):
    # importing works (scene authoring needs no OpenGL), rendering names the packages.
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    env.pop("PYOPENGL_PLATFORM", None)
    code = textwrap.dedent("""
        import ctypes.util
        real = ctypes.util.find_library
        ctypes.util.find_library = lambda name: None if name == "OSMesa" else real(name)
        import numpy as np
        from sim.mujoco.gl import RenderBackendError
        from sim.mujoco.scene import build_scene, compile_spec, library_objects
        from sim.mujoco.render import OffscreenRenderer
        model = compile_spec(build_scene(library_objects()[:1], np.zeros((1, 2))))
        try:
            OffscreenRenderer(model, 16, 16)
        except RenderBackendError as exc:
            print(exc)
        else:
            print("no error")
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "libosmesa6" in run.stdout and "OSMesa library is not installed" in run.stdout, run.stdout
    assert "doctor.py" in run.stdout


def test_renderer_in_a_fork_of_a_rendering_process_raises_instead_of_hanging():
    code = textwrap.dedent("""
        import os
        import numpy as np
        from sim.mujoco.render import OffscreenRenderer
        from sim.mujoco.scene import build_scene, compile_spec, library_objects
        model = compile_spec(build_scene(library_objects()[:1], np.zeros((1, 2))))
        OffscreenRenderer(model, 16, 16).close()
        pid = os.fork()
        if pid == 0:
            try:
                OffscreenRenderer(model, 16, 16)
            except RuntimeError as exc:
                print("child:", exc, flush=True)
                os._exit(3)
            os._exit(0)
        _, status = os.waitpid(pid, 0)
        print("exit", os.waitstatus_to_exitcode(status))
    """)
    # A regression would hang in the child's context creation: the timeout turns it into a failure.
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=90)
    assert run.returncode == 0, run.stderr
    assert "exit 3" in run.stdout, run.stdout
    assert '"spawn"' in run.stdout and '"forkserver"' in run.stdout


@pytest.mark.slow  # subprocesses or many envs, several seconds: the fast tier keeps its time budget
def test_sb3_fork_workers_after_rendering_fail_fast():
    # The real case: SubprocVecEnv(start_method="fork") after the parent made a MuJoCo env.
    code = textwrap.dedent("""
        from stable_baselines3.common.vec_env import SubprocVecEnv
        from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
        LandmarkLocalizationMuJoCoEnv(n_landmarks=1).close()
        try:
            SubprocVecEnv([lambda: LandmarkLocalizationMuJoCoEnv(n_landmarks=1)], start_method="fork")
        except Exception as exc:
            print("raised", type(exc).__name__)
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=90)
    assert "start_method" in run.stderr + run.stdout, (run.stdout, run.stderr[-2000:])


def test_an_inherited_rendered_env_raises_in_a_forked_child_on_every_call():
    # Stepping (or rendering, or resetting) an env whose renderer the parent created used to hang.
    code = textwrap.dedent("""
        import multiprocessing as mp
        from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
        env = LandmarkLocalizationMuJoCoEnv(n_landmarks=1, render_mode="rgb_array")
        env.reset(seed=0)
        env.step([0.1, 0.0])

        def child(conn):
            for name, call in (("step", lambda: env.step([0.1, 0.0])), ("render", env.render),
                               ("reset", lambda: env.reset(seed=1)), ("step", lambda: env.step([0.0, 0.1]))):
                try:
                    call()
                    conn.send(f"{name}: no error")
                except RuntimeError as exc:
                    conn.send(f"{name}: {type(exc).__name__}: {exc}")
            env.close()
            conn.send("closed")

        parent, other = mp.get_context("fork").Pipe()
        proc = mp.get_context("fork").Process(target=child, args=(other,))
        proc.start()
        for _ in range(5):
            if not parent.poll(60):
                proc.kill()
                print("HANG")
                break
            print(parent.recv(), flush=True)
        proc.join(30)
        env.step([0.0, 0.1])  # the parent's env is untouched
        print("parent ok")
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=150)
    lines = run.stdout.splitlines()
    assert run.returncode == 0 and "HANG" not in lines, (run.stdout, run.stderr[-2000:])
    assert sum("ForkedContextError" in line and '"spawn"' in line for line in lines) == 4, run.stdout
    assert lines[-2:] == ["closed", "parent ok"], run.stdout


# -- user meshes and layouts -----------------------------------------------------------
def test_authored_scene_compiles_and_steps(tmp_path):
    trimesh.creation.icosphere().export(tmp_path / "ball.obj")
    trimesh.creation.box(extents=(1, 2, 0.5)).export(tmp_path / "slab.ply")
    trimesh.creation.cylinder(0.3, 0.2).export(tmp_path / "disc.glb")
    meshes = load_user_meshes([tmp_path / "ball.obj", tmp_path / "slab.ply", tmp_path / "disc.glb"], footprint=0.6)
    assert [m.name for m in meshes] == ["ball", "slab", "disc"]
    for m in meshes:
        assert m.footprint == pytest.approx(0.6) and abs(m.mesh.bounds[0, 2]) < 1e-9
        np.testing.assert_allclose(m.mesh.bounds[:, :2].mean(axis=0), 0, atol=1e-9)
    out = write_scene_files(tmp_path / "scene", meshes, np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [3.0, 3.0]]))
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nmocap == 5 and step_warnings(model) == {}


def test_author_scene_script(tmp_path):
    trimesh.creation.icosphere().export(tmp_path / "rock.stl")
    layout = {
        "configs": {"2": {"horizon": 5, "bound": 4, "episodes": [{"landmarks": [[1, 1], [-2, 0]], "agent": [0, 0]}]}}
    }
    (tmp_path / "layout.json").write_text(json.dumps(layout))
    run = author("--meshes", tmp_path / "rock.stl", "--landmarks", "3", "--out", tmp_path / "a")
    assert run.returncode == 0, run.stderr
    assert mujoco.MjModel.from_xml_path(str(tmp_path / "a" / assets.SCENE_FILE)).nmocap == 4
    args = ["--meshes", tmp_path / "rock.stl", "--layout", tmp_path / "layout.json", "--landmarks", "2"]
    run = author(*args, "--out", tmp_path / "b")
    assert run.returncode == 0, run.stderr
    assert author("--meshes", tmp_path / "nope.obj", "--out", tmp_path / "c").returncode == 2


def author(*args):
    """Run the command's ``main`` in this process; its exit code and output as a CompletedProcess."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = author_scene.main([str(a) for a in args])
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def assert_one_line_error(run):
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert "Traceback" not in run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), run.stderr


def test_author_scene_refuses_a_file_or_unwritable_out_before_writing(tmp_path):
    trimesh.creation.icosphere().export(tmp_path / "ball.stl")
    (tmp_path / "taken").write_text("not a folder")
    run = author("--meshes", tmp_path / "ball.stl", "--out", tmp_path / "taken")
    assert_one_line_error(run)
    assert "is a file" in run.stderr and (tmp_path / "taken").read_text() == "not a folder"
    run = author("--meshes", tmp_path / "ball.stl", "--out", tmp_path / "taken" / "scene")  # under a file
    assert_one_line_error(run)
    assert "cannot be created" in run.stderr
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        try:
            run = author("--meshes", tmp_path / "ball.stl", "--out", locked / "scene")
            assert_one_line_error(run)
            assert "not writable" in run.stderr
        finally:
            locked.chmod(0o700)


def test_author_scene_layout_error_leaves_nothing_behind(tmp_path):
    trimesh.creation.icosphere().export(tmp_path / "ball.stl")
    (tmp_path / "layout.json").write_text(json.dumps({"landmarks": [[0.0, 0.0], [0.1, 0.0]]}))  # overlapping
    out = tmp_path / "out"
    run = author("--meshes", tmp_path / "ball.stl", "--layout", tmp_path / "layout.json", "--out", out)
    assert_one_line_error(run)
    assert "overlap" in run.stderr
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ball.stl", "layout.json"]  # no staging folder either


def test_author_scene_replaces_an_old_folder_whole(tmp_path):
    trimesh.creation.icosphere().export(tmp_path / "ball.stl")
    out = tmp_path / "out"
    (out / "meshes").mkdir(parents=True)
    (out / OUTPUT_MARKER).write_text("")  # an earlier output of the project
    (out / "meshes" / "stale.stl").write_text("old")
    run = author("--meshes", tmp_path / "ball.stl", "--out", out)
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in (out / "meshes").iterdir()) == ["ball.stl", "quadrotor.stl"]


def test_obj_with_a_latin1_comment_loads(tmp_path):
    path = tmp_path / "tetra.obj"
    body = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
    path.write_bytes(b"# mod\xe8le \xe0 la main\n" + body)  # Latin-1, not UTF-8
    (info,) = load_user_meshes([path], footprint=0.6)
    assert len(info.mesh.faces) == 4 and info.footprint == pytest.approx(0.6)
    run = author("--meshes", path, "--out", tmp_path / "out")
    assert run.returncode == 0, run.stderr


def write(path, text):
    path.write_text(text)
    return path


def export(path, mesh):
    mesh.export(path)
    return path


FLAT = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]])
SLIVER = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda d: d / "missing.obj", "does not exist"),
        (lambda d: write(d / "empty.obj", ""), "is empty"),
        (lambda d: write(d / "text.stl", "hello, I am not a mesh\n"), "not a readable mesh|empty|not a triangle"),
        (lambda d: write(d / "notes.txt", "x"), "unsupported type"),
        (lambda d: export(d / "flat.obj", FLAT), "degenerate"),
        (lambda d: export(d / "sliver.obj", SLIVER), "degenerate|empty|readable"),
    ],
)
def test_bad_meshes_give_clear_errors(tmp_path, make, message):
    path = make(tmp_path)
    with pytest.raises(ValueError, match=message):
        load_user_meshes([path])


def test_mesh_over_mujocos_face_limit_is_refused_first_with_the_limit_and_the_file(tmp_path, monkeypatch):
    sphere = trimesh.creation.icosphere(subdivisions=2)  # 320 faces
    sphere.export(tmp_path / "dense.stl")
    monkeypatch.setattr(meshes, "MAX_FACES", 100)
    run = author("--meshes", tmp_path / "dense.stl", "--out", tmp_path / "out")
    assert_one_line_error(run)
    assert "dense.stl" in run.stderr and "320 faces" in run.stderr and "limit of 100" in run.stderr
    assert "decimate" in run.stderr and not (tmp_path / "out").exists()


def test_a_directory_given_as_a_mesh_is_named_a_directory(tmp_path):
    (tmp_path / "meshes.obj").mkdir()
    run = author("--meshes", tmp_path / "meshes.obj", "--out", tmp_path / "out")
    assert_one_line_error(run)
    assert "is a directory" in run.stderr and "does not exist" not in run.stderr


def test_non_ascii_mesh_names_are_unique_deterministic_and_mjcf_safe(tmp_path):
    for stem in ("ä", "ö", "a", "中", "文"):
        trimesh.creation.box().export(tmp_path / f"{stem}.obj")
    paths = [tmp_path / f"{stem}.obj" for stem in ("ä", "ö", "a", "中", "文")]
    names = [m.name for m in load_user_meshes(paths)]
    assert len(set(names)) == 5 and names[2] == "a"
    assert names == [mesh_name(p) for p in paths]  # the same on every run
    assert all(n.isascii() and (n[0].isalpha() or n[0] == "_") for n in names)
    assert names[0].startswith("a_") and names[1].startswith("o_")
    run = author("--meshes", *paths[:2], "--out", tmp_path / "scene")
    assert run.returncode == 0, run.stderr
    assert mujoco.MjModel.from_xml_path(str(tmp_path / "scene" / assets.SCENE_FILE)).nmocap == 3


def test_duplicate_mesh_names(tmp_path):
    trimesh.creation.box().export(tmp_path / "a.obj")
    (tmp_path / "sub").mkdir()
    trimesh.creation.box().export(tmp_path / "sub" / "a.obj")
    with pytest.raises(ValueError, match="duplicate mesh names"):
        load_user_meshes([tmp_path / "a.obj", tmp_path / "sub" / "a.obj"])
    with pytest.raises(ValueError, match="at least one"):
        load_user_meshes([])


@pytest.mark.parametrize(
    ("layout", "message"),
    [
        (np.zeros((3,)), "Nx2"),
        (np.zeros((0, 2)), "Nx2"),
        (np.array([[0.0, np.nan]]), "finite"),
        (np.array([[500.0, 0.0]]), "ground"),
        (np.array([[0.0, 0.0], [0.3, 0.0]]), "overlap"),
    ],
)
def test_bad_layouts_give_clear_errors(layout, message):
    with pytest.raises(ValueError, match=message):
        check_authored_layout(layout, [0.6] * max(len(layout), 1), CFG.ground_half_size)


def test_scene_builder_rejects_bad_objects(library):
    with pytest.raises(ValueError, match="duplicate"):
        build_scene([library[0], library[0]], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="unknown library object"):
        library_objects(["teapot"])


def test_the_sensor_floor_is_the_grounds_grid_in_its_own_group():
    library = library_objects()[:1]
    model = compile_spec(build_scene(library, np.zeros((1, 2)), CFG))
    floor = model.geom(assets.SENSOR_FLOOR_GEOM)
    ground = model.geom(assets.FLOOR_GEOM)
    assert floor.group[0] == assets.GROUP_SENSOR_FLOOR and floor.contype[0] == floor.conaffinity[0] == 0
    assert floor.size[0] == CFG.sensor_floor_half_size < CFG.ground_half_size
    # Its cells are the ground's: MuJoCo's cell for the ground's size and spacing.
    assert floor.size[2] == max(ground.size[2], ground.size[0] / (mujoco.mjMAXPLANEGRID - 2))
    assert assets.GROUP_SENSOR_FLOOR not in assets.DOWN_CAMERA_GROUPS + assets.CHASE_CAMERA_GROUPS
    for config in (SceneConfig(sensor_floor_half_size=0.0), SceneConfig(ground_half_size=20.0)):
        model = compile_spec(build_scene(library, np.zeros((1, 2)), config))
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, assets.SENSOR_FLOOR_GEOM) == -1
    with pytest.raises(ValueError, match="sensor_floor_half_size"):
        SceneConfig(sensor_floor_half_size=-1.0)
