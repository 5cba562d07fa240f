"""policies.experiments.prioritization: the metrics, a planner that must skip the known landmark, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policies.episodes import EpisodeSet, episode_document, generate_episode_sets
from policies.experiments import prioritization as prio
from policies.rollouts import EpisodeResult
from sim.config import TaskConfig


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


def test_summary_shares_of_hand_built_records():
    """Four episodes with known shares: two clearly less (below half), one merely less, one more."""
    shares = [(0.1, 0.5), (0.3, 0.5), (0.6, 0.5), (0.0, 0.4)]

    def metrics(share, last, never):
        return {"sensing_share": share, "logdet_share": share / 2, "first_measured": -1 if never else 1,
                "never": never, "last": last, "reward": 10.0 * share}  # fmt: skip

    records = [
        {
            "episode": i,
            "high_landmark": 0,
            "non_uniform": metrics(a, i == 0, i == 3),
            "uniform": metrics(b, False, False),
        }
        for i, (a, b) in enumerate(shares)
    ]
    config = prio.PrioritizationConfig(clear_ratio=0.5, target=0.8)
    summary = prio.summarize("hand", prio.compare(records, config), config)
    assert [r["clearly_less"] for r in records] == [True, False, False, True]
    assert [r["less"] for r in records] == [True, True, False, True]
    assert summary["clearly_less_fraction"] == 0.5 and summary["less_fraction"] == 0.75
    assert not summary["meets_target"]
    assert summary["non_uniform"]["sensing_share"] == pytest.approx(0.25)
    assert summary["non_uniform"]["last_fraction"] == 0.25 and summary["non_uniform"]["never_fraction"] == 0.25
    assert summary["non_uniform"]["last_or_never_fraction"] == 0.5
    assert summary["uniform"]["last_or_never_fraction"] == 0.0
    lenient = prio.PrioritizationConfig(clear_ratio=0.5, target=0.5)
    assert prio.summarize("hand", records, lenient)["meets_target"]


def test_cli_end_to_end(tmp_path, episodes):
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--landmarks", "3", "--methods", "greedy", "random",
            "--figure-episodes", "2"]  # fmt: skip
    assert prio.main(list(map(str, args))) == 0
    document = json.loads((out / "prioritization.json").read_text())
    assert [s["method"] for s in document["summary"]] == ["greedy", "random"]
    for s in document["summary"]:
        records = document["episodes"][s["method"]]
        assert s["episodes"] == 3 and s["clearly_less_fraction"] == pytest.approx(
            sum(r["non_uniform"]["sensing_share"] < 0.5 * r["uniform"]["sensing_share"] for r in records) / 3, abs=1e-4
        )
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
        (["--base-info", "inf"], "argument --base-info: must be a finite number > 0"),
        (["--target", "nan"], "argument --target: must be a number in (0, 1]"),
        (["--episodes-limit", "0"], "argument --episodes-limit: must be a positive integer"),
        (["--figure-episodes", "-1"], "argument --figure-episodes: must be an integer >= 0"),
    ],
)
def test_bad_input_exits_2_without_outputs(tmp_path, episodes, capsys, extra, message):
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--landmarks", "3", "--methods", "random", *extra]
    assert prio.main(list(map(str, args))) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_a_truncated_checkpoint_is_one_line_and_nothing_is_written(tmp_path, episodes, capsys):
    from conftest import save_untrained_checkpoints

    root = save_untrained_checkpoints(tmp_path / "ckpt", {"ppo-att": "ppo-att"})
    broken = root / "ppo-att" / "n3" / "seed100" / "model.zip"
    broken.write_bytes(broken.read_bytes()[:1000])
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--landmarks", "3", "--methods", "ppo-att", "--checkpoints", root]
    assert prio.main(list(map(str, args))) == 2
    err = capsys.readouterr().err
    assert str(broken) in err and err.count("\n") == 1
    assert not out.exists()


def test_results_file_of_a_rerun_is_byte_identical(tmp_path, episodes):
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--landmarks", "3", "--methods", "greedy", "--figure-episodes", "0"]
    assert prio.main(list(map(str, args))) == 0
    first = (out / "prioritization.json").read_bytes()
    assert prio.main(list(map(str, args))) == 0
    assert (out / "prioritization.json").read_bytes() == first and b"runtime_s" not in first
