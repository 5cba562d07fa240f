import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import write_manifest

pytest.importorskip("mujoco")

from perception.camera import CameraPose
from perception.detection import BACKGROUND
from perception.pose import PoseError
from policies.experiments.exploration_mujoco import check_fidelities
from sim.exploration import MapConfig, rasterize
from sim.exploration_env import ExplorationVecEnv, JointExploration2DEnv
from sim.mujoco.exploration_env import (
    JointExplorationMuJoCoEnv,
    ObstacleReadingConfig,
    ground_level,
    obstacle_points,
    tile_occupancy,
)
from sim.mujoco.fidelity import PRESETS
from sim.mujoco.obstacle_meshes import (
    OBSTACLE_SHAPES,
    ObstacleBlock,
    ObstacleMeshConfig,
    block_mesh,
    sample_blocks,
)
from sim.mujoco.scene import step_warnings

ROOT = Path(__file__).resolve().parent.parent
BLOCK = [[14.0, 14.0, 16.0, 17.0]]
FAR_LANDMARKS = [[3.0, 3.0], [3.0, 27.0], [27.0, 3.0], [27.0, 27.0], [5.0, 27.0]]
"""Landmarks far from every view of these tests."""


@pytest.fixture(scope="module")
def env():
    e = JointExplorationMuJoCoEnv(fidelity="ideal", rho=0.2, render_mode="rgb_array")
    yield e
    e.close()


def place(env, obstacles, agent, heights=None, shapes=None, landmarks=FAR_LANDMARKS, seed=0):
    options = {"obstacles": obstacles, "agent": agent, "landmarks": landmarks}
    if heights is not None:
        options["obstacle_heights"] = heights
    if shapes is not None:
        options["obstacle_shapes"] = shapes
    return env.reset(seed=seed, options=options)


# -- the meshes ------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", OBSTACLE_SHAPES)
@pytest.mark.parametrize("rect", [(0.0, 0.0, 2.0, 3.0), (3.0, 1.0, 9.0, 3.0), (0.0, 0.0, 1.0, 1.0)])
def test_obstacle_meshes_are_closed_solids_on_the_layout_rectangle(shape, rect):
    import trimesh

    cfg = ObstacleMeshConfig()
    block = ObstacleBlock(rect, 2.0, shape, seed=3)
    verts, faces = block_mesh(block, cfg)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    half = np.array([rect[2] - rect[0], rect[3] - rect[1]]) / 2
    np.testing.assert_allclose(verts[:, :2].min(axis=0), -half)
    np.testing.assert_allclose(verts[:, :2].max(axis=0), half)
    roof = verts[: len(verts) // 2, 2]
    assert roof.max() == pytest.approx(2.0) and roof.min() >= cfg.lowest_roof_share * 2.0 - 1e-9
    assert verts[len(verts) // 2 :, 2].max() == 0.0
    # The footprint is exactly the rectangle: the volume lies between the lowest and highest roof prisms.
    area = 4 * half[0] * half[1]
    assert area * roof.min() - 1e-9 <= mesh.volume <= area * roof.max() + 1e-9


def test_sample_blocks_is_seeded_and_in_range():
    rects = np.array([[0, 0, 2, 2], [4, 4, 6, 9], [10, 10, 11, 12]], dtype=float)
    a = sample_blocks(np.random.default_rng(5), rects)
    b = sample_blocks(np.random.default_rng(5), rects)
    assert a == b and [blk.rect for blk in a] == [tuple(r) for r in rects.tolist()]
    heights = [blk.height for blk in sample_blocks(np.random.default_rng(1), np.tile(rects, (100, 1)))]
    assert 0.5 <= min(heights) < 0.7 and 2.8 < max(heights) <= 3.0
    with pytest.raises(ValueError, match="height_range"):
        ObstacleMeshConfig(height_range=(2.0, 1.0))
    with pytest.raises(ValueError, match="shapes"):
        ObstacleMeshConfig(shapes=("dome",))


# -- the pure reading stages ----------------------------------------------------------------------
def test_tile_occupancy_of_synthetic_points():
    cfg = MapConfig(size=4.0)
    # Tile (row 0, col 1) is x in [1, 2), y in [0, 1): all its points high; tile (1, 0) a third high.
    high = np.array([[1.5, 0.5, 1.0], [1.2, 0.2, 0.9]])
    mixed = np.array([[0.5, 1.5, 1.0], [0.5, 1.6, 0.0], [0.4, 1.2, 0.0]])
    ground = np.array([[3.5, 3.5, 0.01]])
    r = tile_occupancy(np.concatenate([high, mixed, ground]), cfg, np.ones(16, bool))
    assert r.occupancy[1] == 1 and r.occupancy[4] == -1 and r.occupancy[15] == -1 and (r.occupancy == 1).sum() == 1
    assert r.points[1] == 2 and r.points[4] == 3 and r.high[4] == 1 and r.read.sum() == 3
    # Too few points: not read; tiles not asked for: not read; a raised ground lowers every point.
    assert tile_occupancy(high, cfg, np.ones(16, bool), min_points=3).read.sum() == 0
    assert tile_occupancy(high, cfg, np.zeros(16, bool)).read.sum() == 0
    assert tile_occupancy(high, cfg, np.ones(16, bool), ground=0.8).occupancy[1] == -1


def test_ground_level_is_the_debiased_low_quantile():
    from scipy.stats import norm

    rng = np.random.default_rng(0)
    ground = 1.7 + 0.38 * rng.standard_normal(20000)
    assert ground_level(ground, 0.38, 0.15) == pytest.approx(1.7, abs=0.02)
    # A roof over a share r of the image lifts it to the ground's q / (1 − r) quantile (documented bias);
    # one over 90 % is taken for the ground.
    roof = 1.7 + 2.0 + 0.3 * rng.standard_normal(20000)
    lifted = 1.7 + 0.38 * (norm.ppf(0.15 / 0.6) - norm.ppf(0.15))
    assert ground_level(np.r_[ground[:12000], roof[:8000]], 0.38, 0.15) == pytest.approx(lifted, abs=0.02)
    fine = 1.7 + 0.02 * rng.standard_normal(12000)  # with little depth noise the bias is small
    assert ground_level(np.r_[fine, roof[:8000]], 0.02, 0.15) == pytest.approx(1.7, abs=0.01)
    assert ground_level(np.r_[ground[:1000], roof[:19000]], 0.38, 0.15) > 2.5
    assert ground_level(np.zeros(0), 0.38, 0.15) == 0.0


# -- rendered readings ------------------------------------------------------------------------------
def test_reading_of_a_rendered_mesh_block_at_nadir(env):
    place(env, BLOCK, [15.0, 15.5], heights=[1.0], shapes=["bevelled"])
    got = env.sense()
    tiles = got["tiles"]
    truth = rasterize(np.array(BLOCK), env.config.map)
    # The 12 tiles of the FoV (x 13-17, y 14-17) are all read: the block's six occupied, the rest free.
    assert tiles.read.sum() == 12 and not got["hidden"].any() and (tiles.points[tiles.read] > 400).all()
    np.testing.assert_array_equal(tiles.occupancy[tiles.read], truth[tiles.read])
    assert (truth[tiles.read] == 1).sum() == 6
    assert abs(got["ground"]) < 0.02  # the ground level found in the image is z = 0


def test_a_tall_block_hides_the_tiles_behind_it_at_an_off_nadir_pose(env):
    # Camera at x = 14.6 m, 6 m up; a block over x in [15, 16]. Behind its far edge (1.4 m from the
    # nadir) the ground is hidden out to 1.4 · 6 / (6 − h): 2.8 m for h = 3 (all of the tile
    # x in [16, 17] that the image holds), 1.68 m for h = 1.
    centres = env.centres
    behind = int(np.flatnonzero((centres[:, 0] == 16.5) & (centres[:, 1] == 15.5))[0])
    on_block = int(np.flatnonzero((centres[:, 0] == 15.5) & (centres[:, 1] == 15.5))[0])
    before = int(np.flatnonzero((centres[:, 0] == 13.5) & (centres[:, 1] == 15.5))[0])
    rect = [[15.0, 14.0, 16.0, 17.0]]
    place(env, rect, [14.6, 15.5], heights=[3.0], shapes=["flat"])
    tall = env.sense()
    assert tall["hidden"][behind] and not tall["tiles"].read[behind] and tall["tiles"].points[behind] == 0
    assert tall["tiles"].occupancy[on_block] == 1 and tall["tiles"].occupancy[before] == -1
    place(env, rect, [14.6, 15.5], heights=[1.0], shapes=["flat"])
    low = env.sense()["tiles"]
    nominal = (1.0 / env.scene_config.camera.ground_sample_distance) ** 2
    assert low.read[behind] and low.occupancy[behind] == -1
    # Visible from x = 16.28 m (the shadow's end) to 16.6 m (the image's edge, 2 m from the nadir): 32 %.
    assert 0.27 * nominal < low.points[behind] < 0.37 * nominal
    assert low.occupancy[on_block] == 1


def test_a_known_pose_error_shifts_the_reading_by_the_expected_tiles(env):
    place(env, BLOCK, [15.0, 15.5], heights=[1.5], shapes=["flat"])
    got = env.sense()
    true_pose = env.camera_pose()
    truth = rasterize(np.array(BLOCK), env.config.map)
    for shift in ([1.0, 0.0], [0.0, -2.0]):
        wrong = CameraPose(true_pose.position + np.r_[shift, 0.0], true_pose.rotation)
        points = obstacle_points(got["depth"], got["labels"], env.intrinsics, wrong)
        reading = tile_occupancy(points, env.config.map, np.ones(env.config.map.n_tiles, bool), min_points=200)
        moved = rasterize(np.array(BLOCK) + np.r_[shift, shift], env.config.map)
        assert reading.read.sum() >= 12
        np.testing.assert_array_equal(reading.occupancy[reading.read], moved[reading.read])
        assert np.any(reading.occupancy[reading.read] != truth[reading.read])  # a reading error per shifted edge
    # The environment reads its tiles at the estimated pose: the same shift as a navigation error.
    env._flight.pose_error = PoseError(np.array([1.0, 0.0, 0.0]), np.zeros(3))
    tiles = env.sense()["tiles"]
    moved = rasterize(np.array(BLOCK) + 1.0 * np.array([1, 0, 1, 0]), env.config.map)
    assert tiles.read.sum() >= 9
    np.testing.assert_array_equal(tiles.occupancy[tiles.read], moved[tiles.read])


def test_landmark_pixels_do_not_read_as_obstacles(env):
    landmarks = [[15.5, 15.5], *FAR_LANDMARKS[1:]]  # landmark 0 (the crate) under the camera
    place(env, [], [15.5, 15.5], landmarks=landmarks)
    got = env.sense()
    tile = int(np.flatnonzero((env.centres[:, 0] == 15.5) & (env.centres[:, 1] == 15.5))[0])
    assert (got["labels"] == 0).sum() > 100 and got["detection"].detected[0]
    np.testing.assert_allclose(got["detection"].centres[0], [15.5, 15.5], atol=0.03)
    assert got["tiles"].read[tile] and got["tiles"].occupancy[tile] == -1 and got["tiles"].high[tile] == 0
    # Without the segmentation the crate's top would stand above the threshold in that tile.
    unlabelled = np.full_like(got["labels"], BACKGROUND)
    points = obstacle_points(got["depth"], unlabelled, env.intrinsics, env.camera_pose())
    assert tile_occupancy(points, env.config.map, np.ones(env.config.map.n_tiles, bool)).high[tile] > 100
    # The detection is the filter's measurement: the estimate moves onto the crate.
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["measured"][0] and info["reading_errors"] == 0
    np.testing.assert_allclose(info["estimates"][0], [15.5, 15.5], atol=0.05)


# -- the environment -------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_compiles_and_steps_without_warnings_with_the_2d_interface(preset):
    flat = JointExploration2DEnv(rho=0.2)
    e = JointExplorationMuJoCoEnv(fidelity=preset, rho=0.2)
    try:
        assert e.observation_space == flat.observation_space and e.action_space == flat.action_space
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            obs, _ = e.reset(seed=1)
            assert step_warnings(e.model) == {}
            flat.reset(seed=1)
            rewards, read = [], 0
            e.action_space.seed(4)  # this one leaves the map: steps that read no tile
            for _ in range(e.config.horizon):
                obs, reward, terminated, truncated, info = e.step(e.action_space.sample())
                assert e.observation_space.contains(obs) and not truncated
                assert 0 <= info["reading_errors"] <= info["tiles_read"]
                rewards.append(reward)
                read += info["tiles_read"]
        assert terminated and not e.data.warning.number.any()
        assert set(flat.step(np.zeros(2))[4]) <= set(info)
        assert {"tiles_read", "reading_errors", "tiles_hidden", "pixel_counts", "detected"} <= set(info)
        assert read > 0
        assert sum(info["reward_terms"].values()) == pytest.approx(rewards[-1])
        assert e.fidelity.name == preset and len(e.blocks) == len(e.episode.obstacles)
    finally:
        e.close()


def test_same_seed_same_episode_and_2d_layout(env):
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=11)
        blocks = list(env.blocks)
        rewards = [env.step(np.array([0.5, -0.3]))[1] for _ in range(3)]
        runs.append((blocks, rewards, env.episode.obstacles.copy()))
    assert runs[0][0] == runs[1][0] and runs[0][1] == runs[1][1]
    flat = JointExploration2DEnv(rho=0.2)
    flat.reset(seed=11)
    np.testing.assert_array_equal(flat.episode.obstacles, runs[0][2])  # the 2-D episode, draw for draw
    np.testing.assert_array_equal(flat.episode.map_noise, env.episode.map_noise)
    assert env.render().shape[2] == 3


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="below the camera"):
        JointExplorationMuJoCoEnv(obstacles=ObstacleMeshConfig(height_range=(0.5, 10.0)))
    with pytest.raises(ValueError, match="lowest roof"):
        JointExplorationMuJoCoEnv(reading=ObstacleReadingConfig(height_threshold=0.4))
    with pytest.raises(ValueError, match="ground_reference"):
        ObstacleReadingConfig(ground_reference="sky")
    with pytest.raises(ValueError, match="rho"):
        JointExplorationMuJoCoEnv(rho=1.5)
    with pytest.raises(ValueError, match="fidelity preset"):
        JointExplorationMuJoCoEnv(fidelity="perfect")
    with pytest.raises(TypeError, match="rendered camera"):
        JointExplorationMuJoCoEnv(sensor_model=object())
    with pytest.raises(ValueError, match="senses through its own _read"):
        ExplorationVecEnv.from_env(JointExplorationMuJoCoEnv(), 2)
    with pytest.raises(ValueError, match="unknown --fidelity"):
        check_fidelities(["realistic", "best"])
    assert check_fidelities(None) == ["realistic"]


def test_bad_layout_and_block_options_raise(env):
    with pytest.raises(ValueError, match="obstacle"):
        env.reset(options={"obstacles": [[28.0, 28.0, 31.0, 29.0]]})
    with pytest.raises(ValueError, match="obstacle_heights"):
        env.reset(options={"obstacles": BLOCK, "obstacle_heights": [9.0]})
    with pytest.raises(ValueError, match="obstacle_shapes"):
        env.reset(options={"obstacles": BLOCK, "obstacle_shapes": ["dome"]})


def save_untrained_joint_policies(root, rhos=(0.2,)):
    """One untrained joint model saved as every committed seed model of each ρ under ``root``."""
    from stable_baselines3 import PPO

    from policies.experiments.exploration import SEEDS, pretrained_path
    from policies.joint_network import POLICY, joint_policy_kwargs

    kwargs = joint_policy_kwargs()
    model = PPO(POLICY, ExplorationVecEnv(2), n_steps=8, batch_size=16, device="cpu", policy_kwargs=kwargs)
    for rho in rhos:
        for seed in SEEDS:
            path = pretrained_path(rho, seed, root)
            path.parent.mkdir(parents=True)
            model.save(path)
            write_manifest(path, "ppo-joint", {"rho": rho})
    return root


@pytest.mark.slow
def test_eval_cli_compares_2d_and_mujoco(tmp_path, capsys):
    root = save_untrained_joint_policies(tmp_path / "pretrained")
    out = tmp_path / "eval"
    from policies.experiments.exploration_eval import main

    args = ["--env", "mujoco", "--out", str(out), "--limit", "3"]
    args += ["--pretrained", str(root), "--rho", "0.2", "--video", "--fidelity", "ideal", "harsh"]
    assert main(args) == 0
    doc = json.loads((out / "results.json").read_text())
    res = doc["results"]["0.2"]
    assert [(r["env"], r["fidelity"]) for r in res["rows"]] == [("2d", "-"), ("mujoco", "ideal"), ("mujoco", "harsh")]
    assert all(r["episodes"] == 3 for r in res["rows"]) and res["rows"][2]["tiles_read"] > 0
    assert set(res["map_error_gap_pp"]) == {"ideal", "harsh"} and abs(res["map_error_gap_pp"]["ideal"]) < 5
    assert (out / "episode_harsh_rho0.2.mp4").stat().st_size > 0 and (out / "results.md").is_file()
    capsys.readouterr()
    assert main([*args[:6], "--pretrained", str(tmp_path / "none")]) == 2
    assert "does not exist" in capsys.readouterr().err  # a missing family is an error, not left out
    args[3] = str(tmp_path / "eval2")
    assert main([*args, "--fidelity", "best"]) == 2
    assert "unknown --fidelity" in capsys.readouterr().err and not (tmp_path / "eval2").exists()


def test_the_ground_reference_follows_the_navigation_height_error():
    assert not JointExplorationMuJoCoEnv(fidelity="realistic").ground_from_image  # RTK: 1.5 cm
    assert JointExplorationMuJoCoEnv(fidelity="harsh").ground_from_image  # standard GNSS: 2.5 m
    forced = JointExplorationMuJoCoEnv(fidelity="ideal", reading=ObstacleReadingConfig(ground_reference="image"))
    assert forced.ground_from_image
