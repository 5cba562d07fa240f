"""Every input checked before the first step (issue 21): episode files, models, actions, reset options."""

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

import sim  # noqa: F401  (registers the environments)
from policies.episodes import load_episode_file
from policies.experiments import evaluate, exploration_eval, transfer
from policies.experiments.exploration import EPISODES_FILE as LAYOUTS_FILE
from policies.experiments.exploration import PRETRAINED_DIR, load_layouts
from sim.exploration_env import ExplorationVecEnv, JointExploration2DEnv
from sim.landmark_env import LandmarkLocalization2DEnv
from sim.vec_env import LandmarkVecEnv


def one_line_error(capsys):
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


# -- landmark episode files ----------------------------------------------------------------------
def landmark_file(tmp_path, landmarks=None, agent=None, bound=8):
    """A 3-landmark episode file whose episode 1 has the given landmarks or agent."""
    good = {"landmarks": [[1, 1], [-2, 0], [3, -3]], "agent": [0, 0]}
    bad = {**good, **({"landmarks": landmarks} if landmarks is not None else {}), **({"agent": agent} if agent else {})}
    doc = {"configs": {"3": {"horizon": 8, "bound": bound, "episodes": [good, bad]}}}
    path = tmp_path / "episodes.json"
    path.write_text(json.dumps(doc))
    return path


BAD_EPISODES = [
    ({"landmarks": [[50, 1], [0, 0], [1, 1]]}, r"\['landmarks'\] must lie in \[-31, 31\] m .*TaskConfig.reset_limits"),
    ({"landmarks": [[20, 1], [0, 0], [1, 1]]}, r"\['landmarks'\] must lie in \[-8, 8\] m .*configuration's bound"),
    ({"agent": [500, 1]}, r"\['agent'\] must lie in \[-12, 12\] m .*TaskConfig.reset_limits"),
    ({"agent": [20, 1]}, r"\['agent'\] must lie in \[-12, 12\]"),
    ({"agent": ["1", 1]}, "numbers only"),
    ({"agent": [True, 1.0]}, "numbers only"),
    ({"landmarks": [["1", 1], [0, 0], [1, 1]]}, "numbers only"),
    ({"agent": [float("nan"), 1.0]}, "finite"),
    ({"landmarks": [[0, 0], [1, 1]]}, "3x2"),
]


@pytest.mark.parametrize(("change", "match"), BAD_EPISODES)
def test_landmark_episode_file_names_file_configuration_and_episode(tmp_path, change, match):
    path = landmark_file(tmp_path, **change)
    with pytest.raises(ValueError, match=match) as info:
        load_episode_file(path)
    assert str(info.value).startswith(f"{path}: configs['3'].episodes[1]")


@pytest.mark.parametrize(("change", "match"), BAD_EPISODES[:5])
def test_evaluate_and_transfer_refuse_the_episode_in_one_line_before_running(tmp_path, capsys, change, match):
    path = landmark_file(tmp_path, **change)
    assert evaluate.main(["--episodes", str(path), "--out", str(tmp_path / "e")]) == 2
    assert "configs['3'].episodes[1]" in one_line_error(capsys)
    assert transfer.main(["--episodes", str(path), "--out", str(tmp_path / "t")]) == 2
    assert "configs['3'].episodes[1]" in one_line_error(capsys)
    assert not (tmp_path / "e").exists() and not (tmp_path / "t").exists()


def test_evaluate_checks_the_agent_against_the_run_s_motion_noise(tmp_path, checkpoints, capsys):
    path = landmark_file(tmp_path, agent=[10, 0])  # inside ±12 without motion noise, outside ±7 with 0.2
    args = ["--episodes", str(path), "--models", "ppo-att", "--checkpoints", str(checkpoints)]
    assert evaluate.main([*args, "--motion-noise", "0.2", "--out", str(tmp_path / "o")]) == 2
    err = one_line_error(capsys)
    assert str(path) in err and "episodes[1]['agent'] must lie in [-7, 7]" in err


def test_a_seed_folder_without_its_manifest_is_an_error(tmp_path, checkpoints, episodes, capsys):
    root = tmp_path / "ckpt"
    shutil.copytree(checkpoints, root)
    manifest = root / "ppo-att" / "n3" / "seed10" / "manifest.json"
    manifest.unlink()
    args = ["--episodes", str(episodes), "--models", "ppo-att", "--landmarks", "3", "--checkpoints", str(root)]
    assert evaluate.main([*args, "--out", str(tmp_path / "o")]) == 2
    err = one_line_error(capsys)
    assert str(manifest) in err and "does not exist" in err


def test_shard_results_do_not_depend_on_the_torch_thread_count():
    # Seed model 0's 10 episodes of 8 landmarks differ in the 6th decimal between 1 and 2 threads
    # when the policy runs with the process's thread count.
    args = evaluate.build_parser().parse_args(["--models", "ppo-att", "--landmarks", "8"])
    shard = evaluate.plan_shards(evaluate.plan(args))[0]
    threads = torch.get_num_threads()
    try:
        runs = []
        for count in (1, 2):
            torch.set_num_threads(count)
            runs.append(json.dumps([r.summary() for r in evaluate.run_shard(shard)]))
            assert torch.get_num_threads() == count  # restored after the shard
    finally:
        torch.set_num_threads(threads)
    assert runs[0] == runs[1] and len(shard.episodes) == 10


# -- exploration episode files ---------------------------------------------------------------------
def layout_file(tmp_path, **change):
    doc = json.loads(LAYOUTS_FILE.read_text())
    top = {k: change.pop(k) for k in ("horizon", "n_landmarks", "area") if k in change}
    doc.update(top)
    doc["episodes"] = doc["episodes"][:3]
    doc["episodes"][2].update(change)
    path = tmp_path / "layouts.json"
    path.write_text(json.dumps(doc))
    return path


BAD_LAYOUTS = [
    ({"landmarks": [[21, 21]] * 3}, r"episodes\[2\]\['landmarks'\] must be an 5x2"),
    ({"landmarks": [[float("nan"), 21]] + [[21, 21]] * 4}, "finite"),
    ({"landmarks": [["21", 21]] + [[21, 21]] * 4}, "numbers only"),
    ({"agent": [True, 15.0]}, "numbers only"),
    ({"agent": ["15", "15"]}, "numbers only"),
    ({"agent": [1e9, 15]}, r"\['agent'\] must lie inside the map \[0, 30\]"),
    ({"landmarks": [[100, 100]] + [[21, 21]] * 4}, r"\['landmarks'\] must lie inside the map"),
    ({"obstacles": [[1, 2, 3]]}, r"episodes\[2\]\['obstacles'\]: obstacles must be a list of \[x0, y0, x1, y1\]"),
    ({"obstacles": [[1, 2, 3, 4], [1, 2]]}, r"episodes\[2\]\['obstacles'\] must be an array of numbers"),
    ({"obstacles": [[5, 5, 1, 1]]}, r"episodes\[2\]\['obstacles'\]: each obstacle rectangle needs x1 > x0"),
    ({"horizon": 30}, "'horizon' is 30, but the task has 15"),
    ({"n_landmarks": 3}, "'n_landmarks' is 3, but the task has 5"),
    ({"area": 40.0}, "'area' is 40.0, but the task has 30.0"),
]


@pytest.mark.parametrize(("change", "match"), BAD_LAYOUTS)
def test_exploration_layouts_are_checked_as_reset_checks_them(tmp_path, change, match):
    path = layout_file(tmp_path, **change)
    with pytest.raises(ValueError, match=match) as info:
        load_layouts(path)
    assert str(path) in str(info.value)


def test_exploration_eval_refuses_a_bad_layout_in_one_line(tmp_path, capsys):
    path = layout_file(tmp_path, agent=[1e9, 15])
    assert exploration_eval.main(["--episodes", str(path), "--out", str(tmp_path / "o"), "--no-pretrained"]) == 2
    err = one_line_error(capsys)
    assert str(path) in err and "episodes[2]['agent']" in err and not (tmp_path / "o").exists()


def test_exploration_eval_limit_zero_names_limit(tmp_path, capsys):
    assert exploration_eval.main(["--limit", "0", "--out", str(tmp_path / "o")]) == 2
    err = one_line_error(capsys)
    assert "--limit" in err and "--figure-episode" not in err


@pytest.fixture
def joint_family(tmp_path):
    """A copy of the committed ρ = 0.2 joint policies (three seed folders)."""
    root = tmp_path / "pretrained"
    shutil.copytree(PRETRAINED_DIR / "ppo-joint-rho0.2", root / "ppo-joint-rho0.2")
    return root


@pytest.mark.parametrize("case", ["missing model", "missing manifest", "truncated"])
def test_exploration_eval_broken_joint_family_is_one_line(tmp_path, capsys, joint_family, case):
    model = joint_family / "ppo-joint-rho0.2" / "seed10" / "model.zip"
    named = model
    if case == "missing model":
        model.unlink()
    elif case == "missing manifest":
        named = model.with_name("manifest.json")
        named.unlink()
    else:
        model.write_bytes(model.read_bytes()[:300])
    args = ["--pretrained", str(joint_family), "--rho", "0.2", "--limit", "3", "--out", str(tmp_path / "o")]
    assert exploration_eval.main(args) == 2
    assert str(named) in one_line_error(capsys)


@pytest.mark.parametrize("content", [b"not a zip", None])
def test_exploration_eval_model_flag_that_is_not_a_joint_model_is_one_line(tmp_path, capsys, content):
    path = tmp_path / "model.zip"
    if content is None:  # a PPO model of the landmark task
        shutil.copy(PRETRAINED_DIR / "ppo-att" / "n5" / "seed0" / "model.zip", path)
    else:
        path.write_bytes(content)
    args = ["--no-pretrained", "--model", f"mine:0.2={path}", "--limit", "3", "--out", str(tmp_path / "o")]
    assert exploration_eval.main(args) == 2
    err = one_line_error(capsys)
    assert "--model mine:0.2" in err and str(path) in err


# -- environments ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("env_id", "bad"),
    [("LandmarkLocalization2D-v0", {"agent": [500, 1]}), ("JointExploration2D-v0", {"agent": [500, 1]})],
)
def test_a_refused_reset_leaves_a_made_env_working(env_id, bad):
    env = gym.make(env_id)
    fresh = gym.make(env_id)
    with pytest.raises(ValueError, match="agent"):
        env.reset(seed=3, options=bad)
    obs, _ = env.reset(seed=0)
    expected, _ = fresh.reset(seed=0)
    action = np.array([0.5, 0.1])
    step, fresh_step = env.step(action), fresh.step(action)
    assert np.array_equal(step[1], fresh_step[1]) and step[2:4] == fresh_step[2:4]
    env.step([0.2, -0.3])


STRING_ACTIONS = ["0.5", ["0.5", "0.1"], [True, 0.1], np.array(["0.5", "0.1"]), np.array([True, False])]


@pytest.mark.parametrize("make", [LandmarkLocalization2DEnv, JointExploration2DEnv])
@pytest.mark.parametrize("action", STRING_ACTIONS)
def test_single_envs_refuse_strings_and_booleans_as_actions(make, action):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="numbers only"):
        env.step(action)
    for ok in (np.array([0.5, 0.1], dtype=np.float32), np.array([1, 0]), [0.5, 0.1], (0, 1)):
        env.step(ok)


@pytest.mark.parametrize("make", [lambda: LandmarkVecEnv(2, n_landmarks=3), lambda: ExplorationVecEnv(2)])
def test_batched_envs_refuse_strings_and_booleans_as_actions(make):
    venv = make()
    venv.reset()
    for bad in (["0.5", "0.1", "0", "0"], [["0.5", "0.1"], ["0", "0"]], [[True, 0.1], [0.0, 0.0]]):
        with pytest.raises(ValueError, match="numbers only"):
            venv.step_async(bad)
    with pytest.raises(ValueError, match="2x2 numbers"):
        venv.step_async(np.zeros(3))
    venv.step(np.zeros((2, 2), dtype=np.float32))
    venv.step([[0.1, 0.2], [0.3, 0.4]])


def test_transfer_refuses_a_bound_beyond_the_mujoco_ground_before_running(tmp_path, capsys):
    path = landmark_file(tmp_path, bound=100)
    assert transfer.main(["--episodes", str(path), "--out", str(tmp_path / "t")]) == 2
    err = one_line_error(capsys)
    assert str(path) in err and "configs['3']" in err and "ground plane" in err
