import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from perception.noise import DepthNoise
from sim.exploration import MapConfig, rasterize, tile_centres, tiles_in_fov
from sim.exploration_env import JointExploration2DEnv, observation_space
from sim.mujoco.exploration_env import (
    OBSTACLE_HEIGHT,
    JointExplorationMuJoCoEnv,
    tile_occupancy,
)
from sim.mujoco.scene import step_warnings

ROOT = Path(__file__).resolve().parent.parent
BLOCK = [[14.0, 14.0, 16.0, 17.0]]


@pytest.fixture(scope="module")
def env():
    e = JointExplorationMuJoCoEnv(rho=0.2, depth_noise=DepthNoise(), render_mode="rgb_array")
    yield e
    e.close()


def test_tile_occupancy_of_synthetic_points():
    cfg = MapConfig(size=4.0)
    # Tile (row 0, col 1) is x in [1, 2), y in [0, 1): all its points high; tile (1, 0) a third high.
    high = np.array([[1.5, 0.5, 1.0], [1.2, 0.2, 0.9]])
    mixed = np.array([[0.5, 1.5, 1.0], [0.5, 1.6, 0.0], [0.4, 1.2, 0.0]])
    ground = np.array([[3.5, 3.5, 0.01]])
    occ, count = tile_occupancy(np.concatenate([high, mixed, ground]), cfg, np.ones(16, bool))
    assert occ[1] == 1 and occ[4] == -1 and occ[15] == -1 and (occ == 1).sum() == 1
    assert count[1] == 2 and count[4] == 3 and count[15] == 1
    occ, _ = tile_occupancy(high, cfg, np.zeros(16, bool))  # tiles not read stay free
    assert (occ == -1).all()


def test_depth_of_a_known_block_is_analytic_and_reads_its_tiles(env):
    env.reset(seed=0, options={"obstacles": BLOCK, "agent": [15.0, 15.4]})
    depth = env.depth_image()
    altitude = env.scene_config.camera.altitude
    res = depth.shape[0]
    # The block's top under the camera: depth altitude − height at the image centre; the
    # ground at the left edge (x = 13 m, left of the block) lies at the full altitude.
    assert depth[res // 2, res // 2] == pytest.approx(altitude - OBSTACLE_HEIGHT, abs=1e-3)
    assert depth[res // 2, 0] == pytest.approx(altitude, rel=0.01, abs=0.02)
    seen = tiles_in_fov(np.array([15.0, 15.4]), tile_centres(env.config.map), env.config.sensor)
    reading, count = env.read_tiles(seen)
    truth = rasterize(np.array(BLOCK), env.config.map)
    assert seen.sum() >= 9 and (count[seen] > 50).all()
    np.testing.assert_array_equal(reading[seen], truth[seen])
    assert (truth[seen] == 1).sum() == 6  # the whole 2 × 3 block is in view


def test_compiles_and_steps_without_mujoco_warnings(env):
    assert step_warnings(env.model) == {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=1)
        for _ in range(env.config.horizon):
            env.step(env.action_space.sample())
    assert not env.data.warning.number.any()


def test_same_interface_and_trajectory_as_the_2d_env(env):
    flat = JointExploration2DEnv(rho=0.2)
    assert env.observation_space == flat.observation_space == observation_space(env.config)
    assert env.action_space == flat.action_space
    options = {"obstacles": BLOCK, "agent": [15.0, 15.0]}
    obs, info = env.reset(seed=4, options=options)
    obs2, info2 = flat.reset(seed=4, options=options)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1, 1, 2)
        obs, r, _, _, info = env.step(a)
        obs2, r2, _, _, info2 = flat.step(a)
        # The block reads exactly from depth, so both environments take the same step.
        assert r == pytest.approx(r2) and info["reading_errors"] == 0
        for key in obs:
            np.testing.assert_allclose(obs[key], obs2[key])
    assert set(info2) <= set(info) and info["tiles_read"] > 0
    assert env.render().shape[2] == 3


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="obstacle_height"):
        JointExplorationMuJoCoEnv(obstacle_height=10.0)
    with pytest.raises(ValueError, match="rho"):
        JointExplorationMuJoCoEnv(rho=1.5)


def test_bad_layout_raises(env):
    with pytest.raises(ValueError, match="obstacle"):
        env.reset(options={"obstacles": [[28.0, 28.0, 31.0, 29.0]]})


def save_untrained_joint_policies(root, rhos=(0.2,)):
    """One untrained joint model saved as every committed seed model of each ρ under ``root``."""
    from stable_baselines3 import PPO

    from policies.experiments.exploration import SEEDS, pretrained_path
    from policies.joint_network import POLICY, joint_policy_kwargs
    from sim.exploration_env import ExplorationVecEnv

    kwargs = joint_policy_kwargs()
    model = PPO(POLICY, ExplorationVecEnv(2), n_steps=8, batch_size=16, device="cpu", policy_kwargs=kwargs)
    for rho in rhos:
        for seed in SEEDS:
            path = pretrained_path(rho, seed, root)
            path.parent.mkdir(parents=True)
            model.save(path)
    return root


@pytest.mark.slow
def test_eval_cli_compares_2d_and_mujoco(tmp_path):
    root = save_untrained_joint_policies(tmp_path / "pretrained")
    out = tmp_path / "eval"
    cmd = [sys.executable, "scripts/exploration_eval.py", "--env", "mujoco", "--out", str(out), "--limit", "3"]
    cmd += ["--pretrained", str(root), "--rho", "0.2", "--video"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "results.json").read_text())
    rows = doc["results"]["0.2"]["rows"]
    assert [r["env"] for r in rows] == ["2d", "mujoco"] and all(r["episodes"] == 3 for r in rows)
    assert abs(doc["results"]["0.2"]["map_error_gap_pp"]) < 5
    assert (out / "episode_rho0.2.mp4").stat().st_size > 0 and (out / "results.md").is_file()
    bad = subprocess.run(
        [*cmd[:6], "--pretrained", str(tmp_path / "none")], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert bad.returncode == 2 and "committed ppo-joint" in bad.stderr
