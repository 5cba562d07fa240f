"""The core CLI scripts end to end on tiny budgets, and their errors on bad input."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import save_untrained_checkpoints

from policies.evaluation import episode_document, generate_episode_sets, load_episode_file

ROOT = Path(__file__).resolve().parent.parent


def run(script, *args, timeout=300):
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Tiny (untrained) PPO-att and PPO-mlp checkpoints for 3 landmarks, three seeds each."""
    return save_untrained_checkpoints(tmp_path_factory.mktemp("ckpt"), {"ppo-att": "ppo-att", "ppo-mlp": "ppo-mlp"})


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    path = tmp_path_factory.mktemp("ep") / "episodes.json"
    path.write_text(json.dumps(episode_document(generate_episode_sets([3, 5], 6, seed=1))))
    return path


def test_make_episodes_is_seeded(tmp_path):
    assert run("make_episodes.py", "--out", tmp_path / "a.json", "--episodes", "4", "--seed", "3").returncode == 0
    assert run("make_episodes.py", "--out", tmp_path / "b.json", "--episodes", "4", "--seed", "3").returncode == 0
    assert (tmp_path / "a.json").read_text() == (tmp_path / "b.json").read_text()
    sets = load_episode_file(tmp_path / "a.json")
    assert sorted(sets) == [3, 5, 8] and len(sets[8].episodes) == 4 and sets[8].horizon == 18


def test_evaluate_end_to_end(tmp_path, checkpoints, episodes):
    out = tmp_path / "eval"
    res = run(
        "evaluate.py",
        "--episodes",
        episodes,
        "--models",
        "ppo-att",
        "ppo-mlp",
        "--landmarks",
        "3",
        "--checkpoints",
        checkpoints,
        "--out",
        out,
    )
    assert res.returncode == 0, res.stderr
    rows = json.loads((out / "results.json").read_text())["results"]
    assert [(r["model"], r["landmarks"]) for r in rows] == [("ppo-att", 3), ("ppo-mlp", 3)]
    for r in rows:
        assert {"model", "landmarks", "motion_noise", "reward_mean", "reward_std", "mae", "episodes"} <= r.keys()
        assert len(r["episodes"]) == 6
    table = (out / "table.md").read_text()
    assert "18.54 ± 2.90, 0.29" in table  # the paper's PPO-att cell sits beside ours
    assert (out / "trajectories_ppo-att_n3.png").stat().st_size > 1000


def test_evaluate_attention_on_other_counts_and_mlp_refuses(tmp_path, checkpoints, episodes):
    out = tmp_path / "att"
    res = run(
        "evaluate.py",
        "--episodes",
        episodes,
        "--models",
        "ppo-att",
        "--train-landmarks",
        "3",
        "--checkpoints",
        checkpoints,
        "--out",
        out,
        "--motion-noise",
        "0.2",
    )
    assert res.returncode == 0, res.stderr
    rows = json.loads((out / "results.json").read_text())["results"]
    assert [(r["landmarks"], r["train_landmarks"], r["motion_noise"]) for r in rows] == [(3, 3, 0.2), (5, 3, 0.2)]
    res = run(
        "evaluate.py",
        "--episodes",
        episodes,
        "--models",
        "ppo-mlp",
        "--train-landmarks",
        "3",
        "--checkpoints",
        checkpoints,
        "--out",
        tmp_path / "mlp",
    )
    assert res.returncode == 2
    assert "MLP policy trained on 3 landmarks" in res.stderr
    assert not (tmp_path / "mlp" / "results.json").exists()


@pytest.mark.parametrize(
    "content, match",
    [
        ("not json", "not valid JSON"),
        ('{"configs": {}}', "non-empty object"),
        (
            '{"configs": {"3": {"horizon": 8, "bound": 8, "episodes": [{"landmarks": [[0, 0]], "agent": [0, 0]}]}}}',
            "3x2",
        ),
        ('{"configs": {"3": {"horizon": -1, "bound": 8, "episodes": []}}}', "horizon"),
        ('{"configs": {"x": {"horizon": 8, "bound": 8, "episodes": []}}}', "landmark counts"),
    ],
)
def test_evaluate_rejects_bad_episode_files(tmp_path, checkpoints, content, match):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    res = run("evaluate.py", "--episodes", bad, "--checkpoints", checkpoints, "--out", tmp_path / "o")
    assert res.returncode == 2 and match in res.stderr, res.stderr
    assert not (tmp_path / "o").exists()


def test_evaluate_missing_checkpoint_and_unwritable_output(tmp_path, checkpoints, episodes):
    res = run(
        "evaluate.py",
        "--episodes",
        episodes,
        "--models",
        "ppo-att",
        "--checkpoints",
        checkpoints,
        "--out",
        tmp_path / "o",
    )  # has no 5-landmark checkpoints
    assert res.returncode == 2 and "n5/seed0/model.zip does not exist" in res.stderr
    blocker = tmp_path / "file"
    blocker.write_text("")
    res = run(
        "evaluate.py",
        "--episodes",
        episodes,
        "--models",
        "ppo-att",
        "--landmarks",
        "3",
        "--checkpoints",
        checkpoints,
        "--out",
        blocker / "sub",
    )
    assert res.returncode == 2 and "cannot be written" in res.stderr
    assert blocker.read_text() == ""


def test_train_script_tiny_budget_and_bad_input(tmp_path):
    out = tmp_path / "run"
    res = run(
        "train.py",
        "--model",
        "ppo-mlp",
        "--landmarks",
        "3",
        "--steps",
        "2048",
        "--out",
        out,
        "--n-envs",
        "8",
        "--n-steps",
        "64",
        "--batch-size",
        "256",
        "--n-epochs",
        "1",
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["model"] == "ppo-mlp" and manifest["steps"] >= 2048 and manifest["task"]["n_landmarks"] == 3
    assert (out / "model.zip").is_file() and list((out / "tb").iterdir())
    res = run("train.py", "--landmarks", "0", "--out", tmp_path / "x")
    assert res.returncode == 2 and "n_landmarks" in res.stderr
    res = run("train.py", "--bound", "-3", "--out", tmp_path / "y")
    assert res.returncode == 2 and "bound" in res.stderr
    res = run("train.py", "--gamma", "1.5", "--out", tmp_path / "z")
    assert res.returncode == 2 and "gamma must be a number in [0, 1]" in res.stderr
    assert not (tmp_path / "z").exists() or not any((tmp_path / "z").iterdir())


def test_benchmark_writes_json(tmp_path):
    res = run(
        "benchmark.py",
        "--json",
        tmp_path / "b.json",
        "--env-steps",
        "2048",
        "--train-steps",
        "4096",
        "--paper-steps",
        "2048",
        "--mujoco-steps",
        "0",
    )
    assert res.returncode == 0, res.stderr
    figures = json.loads((tmp_path / "b.json").read_text())
    assert {"train_steps_per_s", "paper_setup_steps_per_s", "ratio"} <= figures.keys()
    assert figures["ratio"] == pytest.approx(figures["train_steps_per_s"] / figures["paper_setup_steps_per_s"])
    shutil.rmtree(tmp_path)
