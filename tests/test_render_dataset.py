"""scripts/render_dataset.py: a labelled RGB-D dataset of an authored scene, BOP-like, resumable."""

import json

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from policies.experiments import author_scene, render_dataset
from sim.mujoco import assets
from sim.mujoco.authoring import read_scene
from sim.mujoco.dataset import DatasetRenderer


def authored_scene(folder, *extra):
    """Two landmarks (the library crate and a user slab) and one distractor ball, at fixed places."""
    trimesh.creation.box(extents=(0.7, 0.4, 0.3)).export(str(folder / "slab.stl"))
    trimesh.creation.icosphere(radius=0.25).export(str(folder / "ball.ply"))
    (folder / "layout.json").write_text('{"landmarks": [[0.0, 0.0], [1.0, 0.5]]}')
    argv = ["--meshes", str(assets.library_mesh_path("crate")), str(folder / "slab.stl"), "--layout",
            str(folder / "layout.json"), "--keep-scale", "--distractors", "1", "--bound", "2",
            "--distractor-meshes", str(folder / "ball.ply"), "--out", str(folder / "scene"), *extra]  # fmt: skip
    assert author_scene.main(argv) == 0
    return folder / "scene"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return authored_scene(tmp_path_factory.mktemp("scene"))


@pytest.fixture(scope="module", params=["flat", "hilly"])
def any_scene(request, tmp_path_factory):
    """The scene on the plane, and on a 1 m terrain."""
    extra = ("--terrain", "1.0", "--seed", "3") if request.param == "hilly" else ()
    return authored_scene(tmp_path_factory.mktemp("scene"), *extra)


def run(scene, out, *extra):
    return render_dataset.main(["--scene", str(scene), "--out", str(out), "--no-progress", *map(str, extra)])


def test_a_frame_round_trips_onto_the_object_meshes(any_scene, tmp_path):
    scene = any_scene
    out = tmp_path / "data"
    assert run(scene, out, "--frames", 6, "--chunk", 4, "--size", 96, 72) == 0
    assert sorted(p.name for p in out.iterdir()) == ["000000", "000001", "dataset.json"]
    cameras = json.loads((out / "000000" / "scene_camera.json").read_text())
    gts = json.loads((out / "000000" / "scene_gt.json").read_text())
    infos = json.loads((out / "000000" / "scene_gt_info.json").read_text())
    # Each mesh's surface, densely sampled (about 5 mm apart), for point-to-surface distances.
    surfaces = {p.stem: cKDTree(trimesh.sample.sample_surface(trimesh.load(str(p), force="mesh"), 60000, seed=0)[0])
                for p in (scene / "meshes").glob("*.stl")}  # fmt: skip
    checked = 0
    for frame, cam in cameras.items():
        key = f"{int(frame):06d}"
        depth = cv2.imread(str(out / "000000" / "depth" / f"{key}.png"), cv2.IMREAD_UNCHANGED)
        mask = cv2.imread(str(out / "000000" / "mask" / f"{key}.png"), cv2.IMREAD_UNCHANGED)
        rgb = cv2.imread(str(out / "000000" / "rgb" / f"{key}.png"))
        assert depth.dtype == np.uint16 and mask.dtype == np.uint16 and rgb.shape == (72, 96, 3)
        k = np.array(cam["cam_K"]).reshape(3, 3)
        for obj, info in zip(gts[frame], infos[frame], strict=True):
            v, u = np.nonzero(mask == obj["mask_id"])
            assert info["px_count_visib"] == len(u)
            if len(u) < 20:
                continue
            z = depth[v, u] * cam["depth_scale"]  # mm
            rays = np.linalg.solve(k, np.stack([u + 0.5, v + 0.5, np.ones_like(u, dtype=float)]))
            points = (rays * z).T  # camera frame, mm
            r = np.array(obj["cam_R_m2c"]).reshape(3, 3)
            model = (points - np.array(obj["cam_t_m2c"])) @ r / 1000.0  # model frame, m
            distance, _ = surfaces[obj["obj_name"]].query(model)
            assert np.percentile(distance, 95) < 0.01, (frame, obj["obj_name"])
            assert np.median(distance) < 0.005
            checked += 1
    assert checked >= 2
    kinds = {o["obj_name"]: o["kind"] for frame in gts.values() for o in frame}
    assert kinds == {"crate": "landmark", "slab": "landmark", "ball": "distractor"}


def test_resuming_renders_only_what_is_missing_and_the_same_frames(scene, tmp_path):
    out = tmp_path / "data"
    assert run(scene, out, "--frames", 5, "--chunk", 2) == 0
    before = (out / "000001" / "rgb" / "000003.png").read_bytes()
    import shutil

    shutil.rmtree(out / "000001")
    assert run(scene, out, "--frames", 5, "--chunk", 2) == 0
    assert (out / "000001" / "rgb" / "000003.png").read_bytes() == before
    assert run(scene, out, "--frames", 7, "--chunk", 2) == 0  # the short last chunk is redone, one more added
    assert len(json.loads((out / "000002" / "scene_camera.json").read_text())) == 2
    assert sorted(p.name for p in (out / "000003" / "rgb").iterdir()) == ["000006.png"]


def test_bad_inputs_are_one_line_and_write_nothing(scene, tmp_path, capsys):
    out = tmp_path / "data"
    assert run(scene, out, "--frames", 2) == 0
    assert run(scene, out, "--frames", 2, "--seed", 4) == 2
    assert "holds another dataset (differs in seed)" in capsys.readouterr().err
    other = tmp_path / "other"
    other.mkdir()
    (other / "scene.xml").write_text("<mujoco/>")
    assert run(other, tmp_path / "new", "--frames", 2) == 2
    assert "was not written by scripts/author_scene.py" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def test_bench_merges_into_the_benchmark_file(tmp_path):
    path = tmp_path / "bench.json"
    path.write_text('{"other": 1}')
    figures = render_dataset.bench(sizes=((32, 24),), frames=3)
    render_dataset.merge_bench(path, figures)
    doc = json.loads(path.read_text())
    assert doc["other"] == 1 and doc["dataset_frames_per_s"]["32x24"] > 0


def test_views_along_a_policy_and_float_depth(scene, tmp_path):
    from conftest import save_untrained_checkpoints

    from policies.checkpoints import checkpoint_path

    root = save_untrained_checkpoints(tmp_path / "models", {"ppo-att": "ppo-att"}, n_landmarks=2, fov_shape="square")
    model = checkpoint_path("ppo-att", 2, 0, root)
    out = tmp_path / "data"
    assert run(scene, out, "--frames", 4, "--along-policy", model, "--float-depth") == 0
    cameras = json.loads((out / "000000" / "scene_camera.json").read_text())
    assert [c["camera_yaw"] for c in cameras.values()] == [0.0] * 4
    starts = [c["camera_world"][:2] for c in cameras.values()]
    assert len({tuple(s) for s in starts}) > 1  # the drone moved
    metres = np.load(out / "000000" / "depth_m" / "000002.npy")
    mm = cv2.imread(str(out / "000000" / "depth" / "000002.png"), cv2.IMREAD_UNCHANGED)
    assert metres.dtype == np.float32 and np.allclose(metres * 1000.0, mm, atol=0.51)


def test_chunks_are_shards_any_executor_renders_alike(scene, tmp_path):
    import pickle

    args = render_dataset.build_parser().parse_args(["--scene", str(scene), "--frames", "5", "--chunk", "2"])
    serial = tmp_path / "serial"
    args.out = serial
    render_dataset.render_dataset(args, progress=False)
    args.out = tmp_path / "mapped"
    seen = []

    def backwards(fn, items):
        seen.extend(pickle.loads(pickle.dumps(item)) == item for item in items)
        out = [fn(item) for item in reversed(items)]
        render_dataset.close_renderers()  # as if each ran in a fresh worker
        return out[::-1]

    assert render_dataset.render_dataset(args, progress=False, executor=backwards) == 5
    assert seen == [True] * 3
    for path in sorted(serial.rglob("*.png")):
        assert path.read_bytes() == (tmp_path / "mapped" / path.relative_to(serial)).read_bytes()


def test_the_view_floors_render_as_the_ground(scene):
    # The frames draw the floors' central squares in place of the ground: depth and ids exact, RGB to rounding.
    renderer = DatasetRenderer(read_scene(scene), 96, 72)
    try:
        assert renderer._floor_options is not None
        whole = renderer.option
        r = renderer.renderer
        for i in range(4):
            rgb, depth, mask, _ = renderer.render(0, i)
            cam = renderer.camera
            whole_depth, whole_ids = r.depth_and_segmentation(renderer.data, cam, 96, 72, whole, renderer.labels)
            assert np.array_equal(depth, whole_depth) and np.array_equal(mask, whole_ids + 1)
            full = r.rgb(renderer.data, cam, 96, 72, whole)
            diff = np.abs(rgb.astype(int) - full)
            assert diff.max() <= 1 and np.mean(diff.any(axis=2)) < 0.01
    finally:
        renderer.close()
