"""scripts/prioritization.py: the metrics, a planner that must skip the known landmark, the CLI."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from policies.evaluation import EpisodeResult, EpisodeSet, episode_document, generate_episode_sets
from sim.config import TaskConfig

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "prioritization.py"


def _load_script():
    spec = importlib.util.spec_from_file_location("prioritization", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


prio = _load_script()


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    path = tmp_path_factory.mktemp("ep") / "episodes.json"
    path.write_text(json.dumps(episode_document(generate_episode_sets([3], 3, seed=4))))
    return path


def test_episode_metrics_shares_and_visit_order():
    task = TaskConfig.preset(3, horizon=3)
    landmarks = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])
    trajectory = np.array([[-9.0, 0.0], [0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])  # measures 0, then 1, then 2
    initial = np.full((3, 2), 0.5)
    final = initial + np.array([[1.0, 1.0], [2.0, 2.0], [5.0, 5.0]])
    result = EpisodeResult(3.0, 0.1, trajectory, landmarks, landmarks, final)
    last = prio.episode_metrics(result, initial, 2, task)
    assert last["sensing_share"] == pytest.approx(5 / 8)
    assert last["first_measured"] == 2 and last["last"] and not last["never"]
    first = prio.episode_metrics(result, initial, 0, task)
    assert first["first_measured"] == 0 and not first["last"]
    away = EpisodeResult(0.0, 0.1, np.full((4, 2), 30.0), landmarks, landmarks, initial + 1e-3)
    assert prio.episode_metrics(away, initial, 1, task)["never"]


def test_high_landmark_rules():
    ep = {"landmarks": [[5.0, 5.0], [1.0, 0.0], [-4.0, 2.0]], "agent": [0.0, 0.0]}
    assert prio.high_landmark(ep, "nearest") == 1
    assert prio.high_landmark(ep, "2") == 2
    for bad in ("3", "-1", "first"):
        with pytest.raises(ValueError, match="high-landmark"):
            prio.high_landmark(ep, bad)


def test_the_oracle_skips_the_high_information_landmark_when_time_is_short():
    """Two landmarks, time for one: with uniform information either will do; with one known, the other."""
    es = EpisodeSet(2, 2, 10.0, [{"landmarks": [[4.0, 0.0], [-4.0, 0.0]], "agent": [0.0, 0.0]}])
    config = prio.PrioritizationConfig()
    records, pairs = prio.run_method("oracle", es, [], [0], config, seed=0)
    (record,) = records
    assert record["non_uniform"]["never"] and record["non_uniform"]["sensing_share"] < 0.01
    assert record["clearly_less"] == (record["uniform"]["sensing_share"] > 0.02)
    summary = prio.summarize("oracle", records, config)
    assert summary["non_uniform"]["never_fraction"] == 1.0
    assert len(pairs) == 1 and len(pairs[0]) == 2


def test_cli_end_to_end(tmp_path, episodes):
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--landmarks", "3", "--methods", "greedy", "random",
            "--figure-episodes", "2"]  # fmt: skip
    assert prio.main(list(map(str, args))) == 0
    document = json.loads((out / "prioritization.json").read_text())
    assert [s["method"] for s in document["summary"]] == ["greedy", "random"]
    for s in document["summary"]:
        assert s["episodes"] == 3 and 0 <= s["clearly_less_fraction"] <= 1
        assert set(s["non_uniform"]) == set(s["uniform"]) and "last_or_never_fraction" in s["uniform"]
    assert len(document["episodes"]["greedy"]) == 3
    assert (out / "prioritization_greedy.png").stat().st_size > 0
    assert "sensing share" in (out / "prioritization.md").read_text()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--high-info", "0"], "--high-info"),
        (["--clear-ratio", "2"], "--clear-ratio"),
        (["--landmarks", "8"], "no configuration"),
        (["--methods", "ppo-att", "--checkpoints", "/nonexistent"], "does not exist"),
        (["--high-landmark", "7"], "not a landmark index"),
    ],
)
def test_bad_input_exits_2_without_outputs(tmp_path, episodes, capsys, extra, message):
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--landmarks", "3", "--methods", "random", *extra]
    assert prio.main(list(map(str, args))) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
