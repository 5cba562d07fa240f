"""The core CLI scripts end to end on tiny budgets, and their errors on bad input."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from policies.episodes import load_episode_file
from policies.experiments import evaluate
from policies.reporting import paper_comparison_table, result_row
from policies.rollouts import EpisodeResult
from sim.io import OUTPUT_MARKER

ROOT = Path(__file__).resolve().parent.parent


def run(script, *args, timeout=300):
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_make_episodes_is_seeded(tmp_path):
    assert run("make_episodes.py", "--out", tmp_path / "a.json", "--episodes", "4", "--seed", "3").returncode == 0
    assert run("make_episodes.py", "--out", tmp_path / "b.json", "--episodes", "4", "--seed", "3").returncode == 0
    assert (tmp_path / "a.json").read_text() == (tmp_path / "b.json").read_text()
    sets = load_episode_file(tmp_path / "a.json")
    assert sorted(sets) == [3, 5, 8] and len(sets[8].episodes) == 4 and sets[8].horizon == 18


@pytest.mark.slow  # subprocesses or many envs, several seconds: the fast tier keeps its time budget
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


@pytest.mark.slow  # end to end through a subprocess: seconds of start-up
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
def test_evaluate_rejects_bad_episode_files(tmp_path, checkpoints, content, match, capsys):
    # In process: the command's own main (the end-to-end runs above go through the script).
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    rc = evaluate.main(["--episodes", str(bad), "--checkpoints", str(checkpoints), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and match in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # end to end through a subprocess: seconds of start-up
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


@pytest.mark.training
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


@pytest.mark.slow  # end to end through a subprocess: seconds of start-up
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
        "--exploration-steps",
        "0",  # measured by tests/test_joint_network.py
        "--skip-time-to-quality",  # measured by tests/test_time_to_quality.py
    )
    assert res.returncode == 0, res.stderr
    figures = json.loads((tmp_path / "b.json").read_text())
    assert {"train_steps_per_s", "paper_setup_steps_per_s", "ratio"} <= figures.keys()
    assert figures["ratio"] == pytest.approx(figures["train_steps_per_s"] / figures["paper_setup_steps_per_s"])
    shutil.rmtree(tmp_path)


def test_benchmark_figures_from_known_rates():
    from policies.experiments.benchmark import landmark_figures

    figures = landmark_figures(batched=300_000.0, single=20_000.0, default=9_000.0, paper=800.0)
    assert figures["env_ratio"] == 15.0 and figures["ratio"] == 11.25
    assert figures["default_settings"]["n_envs"] == 64


def test_mujoco_figures_print_rates_bare_render_and_share(capsys):
    from policies.experiments.benchmark import print_mujoco_figures

    presets = ("ideal", "paper", "realistic", "harsh")
    figures = {name: 400.0 for name in presets}
    figures.update(
        bare_render_frames_per_s={"depth_seg": 2000.0, "depth_seg_whole_ground": 600.0, "rgb": 250.0},
        render_share={name: {"step_over_render": 5.0, "outside_render": 0.8} for name in presets},
        processes=2,
        realistic_aggregate=700.0,
        speedup=1.75,
        load_before=[1.0, 1.0, 1.0],
        load_after=[2.0, 2.0, 2.0],
    )
    print_mujoco_figures(figures)
    out = capsys.readouterr().out
    assert "realistic 400 steps/s (80% outside the render, 5.00x its time)" in out
    assert "depth+seg 2,000 frames/s (600 over the whole ground), RGB 250" in out


def _results(rewards, maes):
    z = np.zeros((1, 2))
    return [EpisodeResult(r, m, z, z, z, z, decision_s=1.0) for r, m in zip(rewards, maes, strict=True)]


def test_result_row_and_table_of_hand_built_episodes():
    """Rewards 10, 20, 30 and MAEs 0.1, 0.2, 0.6: mean 20, population std 8.1650, MAE 0.3."""
    row = result_row("ppo-att", 5, 0.2, _results([10.0, 20.0, 30.0], [0.1, 0.2, 0.6]))
    assert (row["reward_mean"], row["reward_std"], row["mae"]) == (20.0, 8.165, 0.3)
    assert row["episodes"][2] == {"reward": 30.0, "mae": 0.6} and "decision_ms" not in row
    table = paper_comparison_table([row])
    assert "| ppo-att | 0.2 | 5 | 20.00 ± 8.16 | 0.300 | 26.53 ± 6.17, 0.33 |" in table


def _eval_args(episodes, checkpoints, out, *extra):
    return [str(a) for a in ("--episodes", episodes, "--models", "ppo-att", "--landmarks", "3", "--checkpoints",
                             checkpoints, "--out", out, *extra)]  # fmt: skip


@pytest.mark.parametrize(
    ("flag", "value", "allowed"),
    [
        ("--fov-size", "0", "> 0"),
        ("--fov-size", "-1", "> 0"),
        ("--fov-size", "nan", "> 0"),
        ("--motion-noise", "inf", ">= 0"),
        ("--motion-noise", "-0.1", ">= 0"),
        ("--landmarks", "0", "positive integer"),
        ("--train-landmarks", "3-x", "counts like 3-5-8"),
    ],
)
def test_evaluate_bad_flag_is_one_line_and_creates_nothing(tmp_path, episodes, capsys, flag, value, allowed):
    out = tmp_path / "out"
    assert evaluate.main(["--episodes", str(episodes), "--out", str(out), flag, value]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: argument {flag}: ") and allowed in err and err.count("\n") == 1
    assert not out.exists()


def test_evaluate_fov_size_flag_is_applied(tmp_path, checkpoints, episodes):
    """A larger FoV sees more: the rewards change (the flag was once dropped when falsy)."""

    def rewards(out, *extra):
        assert evaluate.main(_eval_args(episodes, checkpoints, out, *extra)) == 0
        return json.loads((out / "results.json").read_text())["results"][0]["episodes"]

    assert rewards(tmp_path / "a") != rewards(tmp_path / "b", "--fov-size", "6")


def test_evaluate_results_of_a_rerun_are_byte_identical(tmp_path, checkpoints, episodes):
    out = tmp_path / "out"
    assert evaluate.main(_eval_args(episodes, checkpoints, out)) == 0
    first = (out / "results.json").read_bytes()
    assert evaluate.main(_eval_args(episodes, checkpoints, out)) == 0
    assert (out / "results.json").read_bytes() == first and b"decision_ms" not in first
    (timing,) = json.loads((out / "timings.json").read_text())["timings"]
    assert (timing["method"], timing["landmarks"]) == ("ppo-att", 3) and timing["decision_ms"] > 0


def _break(root, case):
    model = root / "ppo-att" / "n3" / "seed0" / "model.zip"
    if case == "truncated":
        model.write_bytes(model.read_bytes()[:300])
        return model
    if case == "foreign":
        import zipfile

        with zipfile.ZipFile(model, "w") as z:
            z.writestr("data", "{}")
        return model
    manifest = model.with_name("manifest.json")
    manifest.write_text('{"task": ')
    return manifest


@pytest.mark.parametrize("case", ["truncated", "foreign", "manifest"])
def test_evaluate_broken_checkpoint_is_one_line_and_leaves_the_old_output(tmp_path, checkpoints, episodes, capsys,
                                                                          case):  # fmt: skip
    root = tmp_path / "ckpt"
    shutil.copytree(checkpoints, root)
    named = _break(root, case)
    out = tmp_path / "out"
    out.mkdir()
    (out / OUTPUT_MARKER).write_text("")
    (out / "results.json").write_text("older run")
    assert evaluate.main(_eval_args(episodes, root, out)) == 2
    err = capsys.readouterr().err
    assert str(named) in err and err.count("\n") == 1
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "results.json"]
    assert (out / "results.json").read_text() == "older run"
    assert not list(tmp_path.glob(".tmp-*"))


def test_make_episodes_bad_count_is_one_line(tmp_path):
    res = run("make_episodes.py", "--out", tmp_path / "e.json", "--episodes", "0")
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "argument --episodes: must be a positive integer" in res.stderr and not (tmp_path / "e.json").exists()
