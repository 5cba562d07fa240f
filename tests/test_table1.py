"""scripts/reproduce_table1.py end to end on a tiny budget, its reproducibility and its errors."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import save_untrained_checkpoints

from policies.evaluation import LEARNED_METHODS, episode_document, generate_episode_sets

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "reproduce_table1.py"
TINY = ["--icr-iterations", "2", "--icr-online-iterations", "2", "--cem-samples", "20", "--cem-iterations", "2",
        "--cem-populations", "2", "--episodes-limit", "3", "--timing-episodes", "1"]  # fmt: skip
KEYS = {"method", "landmarks", "motion_noise", "reward_mean", "reward_std", "mae", "decision_ms"}


def _load_script():
    spec = importlib.util.spec_from_file_location("reproduce_table1", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


table1 = _load_script()


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Untrained 3-landmark checkpoints for every learned method and seed (the script only needs them to load)."""
    folders = {f: ("ppo-mlp" if f.startswith("ppo-mlp") else "ppo-att") for f in LEARNED_METHODS}
    return save_untrained_checkpoints(tmp_path_factory.mktemp("ckpt"), folders)


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    path = tmp_path_factory.mktemp("ep") / "episodes.json"
    path.write_text(json.dumps(episode_document(generate_episode_sets([3, 5], 4, seed=2))))
    return path


def test_every_method_end_to_end_on_a_tiny_budget(tmp_path, checkpoints, episodes):
    out = tmp_path / "out"
    args = [
        "--episodes",
        episodes,
        "--out",
        out,
        "--checkpoints",
        checkpoints,
        "--landmarks",
        "3",
        "--seeds",
        "0",
        *TINY,
    ]
    proc = subprocess.run(
        [sys.executable, SCRIPT, *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    total = 2 * len(table1.METHODS)  # every method × 2 noise settings
    assert f"[{total:>3}/{total}]" in proc.stdout
    rows = json.loads((out / "results.json").read_text())["results"]
    assert [(r["method"], r["motion_noise"]) for r in rows[:2]] == [("ppo-att", 0.0), ("ppo-att", 0.2)]
    assert {r["method"] for r in rows} == set(table1.METHODS)
    for r in rows:
        assert KEYS <= set(r) and r["landmarks"] == 3 and r["n_episodes"] == 3
        assert r["decision_ms"] > 0 and len(r["episodes"]) == 3
    table = (out / "table.md").read_text()
    assert "11.93 ± 6.71, 0.37" in table  # the paper's iCR-landmark cell beside ours
    assert "| oracle | w/ |" in table and "decision ms" in table


def test_a_seeded_run_is_reproducible(tmp_path, checkpoints, episodes):
    def run(out, seed):
        args = ["--episodes", episodes, "--out", out, "--checkpoints", checkpoints, "--landmarks", "3",
                "--methods", "random", "icr", "icr-online", "oracle", "ppo-att", "--planner-seed", seed,
                *TINY]  # fmt: skip
        assert table1.main(list(map(str, args))) == 0
        rows = json.loads((out / "results.json").read_text())["results"]
        return [(r["method"], r["landmarks"], r["motion_noise"], r["episodes"]) for r in rows]

    first = run(tmp_path / "a", 3)
    assert first == run(tmp_path / "b", 3)
    assert first != run(tmp_path / "c", 4)
    assert len(first) == 10


@pytest.mark.parametrize(("choice", "noises"), [("without", {0.0}), ("with", {0.3})])
def test_noise_choice_runs_only_those_rows(tmp_path, checkpoints, episodes, choice, noises):
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--checkpoints", checkpoints, "--landmarks", "3", "--methods",
            "greedy", "ppo-att", "--noise", choice, "--motion-noise", "0.3", *TINY]  # fmt: skip
    assert table1.main(list(map(str, args))) == 0
    rows = json.loads((out / "results.json").read_text())["results"]
    assert {r["motion_noise"] for r in rows} == noises and len(rows) == 2
    assert ("| w/o |" in (out / "table.md").read_text()) == (choice == "without")


def test_skip_missing_leaves_out_learned_methods_without_checkpoints(tmp_path, checkpoints, episodes, capsys):
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--checkpoints", checkpoints, "--methods", "ppo-mlp", "greedy",
            "--skip-missing", *TINY]  # fmt: skip
    assert table1.main(list(map(str, args))) == 0
    document = json.loads((out / "results.json").read_text())
    assert {(r["method"], r["landmarks"]) for r in document["results"]} == {
        ("ppo-mlp", 3),
        ("greedy", 3),
        ("greedy", 5),
    }
    assert any("ppo-mlp n=5" in note for note in document["skipped"])
    assert "skipped: ppo-mlp n=5" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing-checkpoint", "does not exist"),
        ("bad-episodes", "Expected SPEC §3 schema"),
        ("missing-episodes", "does not exist"),
        ("unknown-landmarks", "no configuration for [8]"),
        ("unwritable", "cannot be written"),
        ("zero-noise", "--motion-noise"),
        ("cem-too-small", "per population"),
    ],
)
def test_bad_input_exits_2_without_outputs(tmp_path, checkpoints, episodes, capsys, case, message):
    out = tmp_path / "out"
    base = ["--episodes", episodes, "--out", out, "--checkpoints", checkpoints, "--methods", "random", *TINY]
    if case == "missing-checkpoint":
        args = [*base, "--methods", "ppo-att"]  # no 5-landmark checkpoints
    elif case == "bad-episodes":
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({"configs": {"3": {"horizon": 8, "bound": 8, "episodes": [{"agent": [0, 0]}]}}}))
        args = [*base, "--episodes", bad]
    elif case == "missing-episodes":
        args = [*base, "--episodes", tmp_path / "nope.json"]
    elif case == "unknown-landmarks":
        args = [*base, "--landmarks", "8"]
    elif case == "unwritable":
        blocker = tmp_path / "file"
        blocker.write_text("")
        out = blocker / "sub"
        args = [*base, "--out", out]
    elif case == "zero-noise":
        args = [*base, "--motion-noise", "0"]
    else:
        args = [*base, "--cem-samples", "3", "--cem-populations", "2"]
    assert table1.main(list(map(str, args))) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
