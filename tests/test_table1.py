"""policies.experiments.table1 (scripts/reproduce_table1.py) on a tiny budget: outputs, reproducibility, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import save_untrained_checkpoints

from policies.checkpoints import LEARNED_METHODS
from policies.episodes import episode_document, generate_episode_sets
from policies.experiments import table1
from sim.io import OUTPUT_MARKER

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "reproduce_table1.py"
TINY = ["--icr-iterations", "2", "--icr-online-iterations", "2", "--cem-samples", "20", "--cem-iterations", "2",
        "--cem-populations", "2", "--episodes-limit", "3", "--timing-episodes", "1"]  # fmt: skip
KEYS = {"method", "landmarks", "motion_noise", "reward_mean", "reward_std", "mae"}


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


@pytest.mark.slow  # end to end, several seconds: the fast tier keeps its time budget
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
    timings = json.loads((out / "timings.json").read_text())["timings"]
    for r, t in zip(rows, timings, strict=True):
        assert KEYS <= set(r) and r["landmarks"] == 3 and r["n_episodes"] == 3 and len(r["episodes"]) == 3
        assert "decision_ms" not in r and "decision_ms_batched" not in r
        assert (t["method"], t["motion_noise"]) == (r["method"], r["motion_noise"])
        assert t["decision_ms"] > 0 and t["decision_ms_batched"] > 0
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
        ("bad-episodes", "Expected episode-file schema"),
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


def test_results_file_of_a_rerun_is_byte_identical(tmp_path, checkpoints, episodes):
    """Wall times live in timings.json, so results.json of the same command is the same bytes."""
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--checkpoints", checkpoints, "--landmarks", "3", "--methods",
            "greedy", "ppo-att", "--noise", "without", *TINY]  # fmt: skip
    assert table1.main(list(map(str, args))) == 0
    first = (out / "results.json").read_bytes()
    assert table1.main(list(map(str, args))) == 0
    assert (out / "results.json").read_bytes() == first
    assert b"decision_ms" not in first and b"runtime_s" not in first
    assert "runtime_s" in json.loads((out / "timings.json").read_text())


def corrupt(root, case):
    """Break the seed-10 ppo-att checkpoint of ``root`` (a copy) in one of three ways; returns the file named."""
    model = root / "ppo-att" / "n3" / "seed10" / "model.zip"
    if case == "truncated":
        model.write_bytes(model.read_bytes()[:500])
        return model
    if case == "foreign":
        import zipfile

        with zipfile.ZipFile(model, "w") as z:
            z.writestr("readme.txt", "not a model")
        return model
    manifest = model.with_name("manifest.json")
    manifest.write_bytes(b'{"task": {"sensor": \xff')
    return manifest


@pytest.mark.parametrize("case", ["truncated", "foreign", "manifest"])
def test_a_broken_checkpoint_or_manifest_is_one_line_naming_it(tmp_path, checkpoints, episodes, capsys, case):
    import shutil

    root = tmp_path / "ckpt"
    shutil.copytree(checkpoints, root)
    named = corrupt(root, case)
    out = tmp_path / "out"
    args = ["--episodes", episodes, "--out", out, "--checkpoints", root, "--landmarks", "3", "--methods", "ppo-att",
            "--skip-missing", *TINY]  # fmt: skip
    assert table1.main(list(map(str, args))) == 2
    err = capsys.readouterr().err
    assert str(named) in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob(".tmp-*"))


@pytest.mark.parametrize(
    ("flag", "value", "allowed"),
    [
        ("--motion-noise", "nan", "> 0"),
        ("--motion-noise", "inf", "> 0"),
        ("--icr-step", "-1", "> 0"),
        ("--landmarks", "0", "positive integer"),
        ("--seeds", "-1", ">= 0"),
        ("--timing-episodes", "x", "integer"),
    ],
)
def test_bad_flag_values_are_one_line_naming_the_flag(tmp_path, episodes, capsys, flag, value, allowed):
    out = tmp_path / "out"
    assert table1.main(["--episodes", str(episodes), "--out", str(out), "--methods", "random", flag, value]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: argument {flag}") and allowed in err and err.count("\n") == 1
    assert not out.exists()


def test_an_older_output_folder_is_replaced_whole_not_mixed(tmp_path, checkpoints, episodes):
    out = tmp_path / "out"
    out.mkdir()
    (out / OUTPUT_MARKER).write_text("")
    (out / "trajectories_icr_n3.png").write_text("from an older run")
    args = ["--episodes", episodes, "--out", out, "--landmarks", "3", "--methods", "random", "--noise", "without",
            *TINY]  # fmt: skip
    assert table1.main(list(map(str, args))) == 0
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "results.json", "table.md", "timings.json"]
