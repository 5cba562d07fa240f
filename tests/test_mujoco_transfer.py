"""scripts/transfer_eval.py end to end, with a tiny PPO-att model trained in the test."""

import importlib.util
import json
from pathlib import Path

import pytest
from stable_baselines3 import PPO

from policies.networks import policy_class, policy_kwargs
from sim.landmark_env import LandmarkLocalization2DEnv

ROOT = Path(__file__).resolve().parents[1]
SEEDS = (0, 10, 100)


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    env = LandmarkLocalization2DEnv(n_landmarks=3, fov_shape="square", fov_size=2.0)
    model = PPO(
        policy_class("ppo-att"),
        env,
        n_steps=64,
        batch_size=32,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs=policy_kwargs("ppo-att"),
    )
    model.learn(128)
    for seed in SEEDS:
        path = root / "n3" / f"seed{seed}" / "model.zip"
        path.parent.mkdir(parents=True)
        model.save(path)
    return root


@pytest.fixture(scope="module")
def episodes_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("episodes") / "episodes.json"
    episodes = [
        {"landmarks": [[1.0, 1.0], [-3.0, 2.0], [4.0, -4.0]], "agent": [0.0, 0.0]},
        {"landmarks": [[-1.0, 0.5], [2.0, 3.0], [-5.0, -5.0]], "agent": [1.0, -1.0]},
        {"landmarks": [[0.0, -2.0], [3.0, 0.0], [-2.0, 4.0]], "agent": [-1.0, 1.0]},
    ]
    path.write_text(json.dumps({"configs": {"3": {"horizon": 8, "bound": 8, "episodes": episodes}}}))
    return path


def load_script():
    spec = importlib.util.spec_from_file_location("transfer_eval", ROOT / "scripts" / "transfer_eval.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TRANSFER_EVAL = load_script()


def run_script(capsys, *args):
    rc = TRANSFER_EVAL.main([str(a) for a in args])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def test_transfer_eval_writes_results_table_figures_and_video(tiny_models, episodes_file, tmp_path, capsys):
    out = tmp_path / "out"
    rc, _, err = run_script(
        capsys, "--episodes", episodes_file, "--models", tiny_models, "--landmarks", 3, "--out", out
    )
    assert rc == 0, err
    doc = json.loads((out / "results.json").read_text())
    rows = {r["env"]: r for r in doc["results"]}
    assert set(rows) == {"2d", "mujoco"}
    for row in rows.values():
        assert row["landmarks"] == 3 and len(row["episodes"]) == 3
        assert {"reward_mean", "reward_std", "mae"} <= set(row)
    assert doc["gap"][0]["landmarks"] == 3 and "meets_target" in doc["gap"][0]
    assert "MuJoCo reward" in (out / "transfer.md").read_text()
    assert (out / "trajectories_n3.png").stat().st_size > 0
    assert (out / "episode_n3.mp4").stat().st_size > 0


def test_transfer_eval_reports_missing_models(episodes_file, tmp_path, capsys):
    rc, _, err = run_script(capsys, "--episodes", episodes_file, "--models", tmp_path / "none", "--out", tmp_path / "o")
    assert rc == 2 and "missing checkpoints" in err
    rc, _, err = run_script(capsys, "--episodes", tmp_path / "nope.json", "--out", tmp_path / "o")
    assert rc == 2 and "does not exist" in err
