"""Runs as tasks' options: the identity and manifest of the committed runs, the migration of earlier identities,
the one factory of runs, and a loop that knows no task by name."""

import ast
import dataclasses
import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from policies.episodes import PRETRAINED_DIR
from policies.experiments.train import parse_args, run_from_args
from policies.run import LATER_OPTIONS, TrainRun, make_run, run_differences
from policies.settings import PPOSettings
from policies.sweeps import load_sweep
from policies.tasks import TASKS, get_task, task_of_model
from policies.tasks.exploration import ExplorationOptions
from policies.tasks.landmark import LandmarkOptions
from sim.config import TaskConfig
from sim.exploration_env import ExplorationConfig

ROOT = Path(__file__).resolve().parent.parent
MANIFESTS = sorted(PRETRAINED_DIR.glob("**/manifest.json"))
WITH_IDENTITY = [p for p in MANIFESTS if "run" in json.loads(p.with_name("train_state.json").read_text())]
"""Runs whose checkpoints stored their identity (the earlier ones stored none)."""
WITH_BUDGET = [p for p in MANIFESTS if "step_budget" in json.loads(p.read_text())]
"""Manifests that record the step budget; the earlier ones' commands rely on defaults that have changed since."""
STATE_FREE = {"commit_note", "exported_from", "commit_when_written", "wall_time_source"}
"""Manifest fields written after training (notes, the export's source), not by the run."""


def committed_run(manifest: dict) -> TrainRun:
    """The run that the manifest's command builds now."""
    return run_from_args(parse_args(shlex.split(manifest["command"])[2:]), manifest["command"])


def test_there_are_committed_runs_with_identities():
    kinds = {json.loads(p.read_text()).get("kind", "landmark") for p in WITH_IDENTITY}
    assert kinds == set(TASKS) and len(WITH_IDENTITY) >= 18 and WITH_BUDGET == WITH_IDENTITY


@pytest.mark.parametrize("path", WITH_IDENTITY, ids=lambda p: str(p.parent.relative_to(PRETRAINED_DIR)))
def test_a_committed_run_folder_is_recognised_by_the_run_its_command_builds(path):
    """The identity a committed checkpoint stores is, key for key and in order, what its command builds now."""
    state = json.loads(path.with_name("train_state.json").read_text())
    run = committed_run(json.loads(path.read_text()))
    assert json.dumps(run.identity()) == json.dumps(state["run"])
    assert run_differences(state["run"], run.identity()) == []


@pytest.mark.parametrize("path", WITH_BUDGET, ids=lambda p: str(p.parent.relative_to(PRETRAINED_DIR)))
def test_a_committed_manifest_is_what_its_run_writes(path):
    """The run of a manifest's command writes that manifest's fields, in its order (later options: the migration)."""
    manifest = json.loads(path.read_text())
    run = committed_run(manifest)
    state = {
        "commit": manifest["commit"],
        "resumed_at_commits": manifest["resumed_at_commits"],
        "wall_s": manifest["wall_time_s"],
        "best_steps": manifest["best_validation"]["steps"],
        "best_reward": manifest["best_validation"]["reward_mean"],
        "evaluations": [manifest["final_validation"]],
    }
    mine = json.loads(json.dumps({**run.manifest_data(state, manifest["steps"]), "torch": manifest["torch"]}))
    assert list(mine) == [k for k in manifest if k not in STATE_FREE]
    described = {k: mine[k] for k in ("task", "network") if k in mine}
    committed = {k: manifest[k] for k in described}
    assert run_differences(committed, described) == []
    assert {k: v for k, v in mine.items() if k not in described} == {k: manifest[k] for k in mine if k not in described}


def test_the_pretrained_sweep_and_the_command_line_build_the_same_runs():
    """One factory: each pretrained.toml trial with a committed new-format manifest is the run of its command."""
    from policies.experiments.train_pretrained import destination

    checked = 0
    for trial in load_sweep(ROOT / "scripts" / "sweeps" / "pretrained.toml").trials:
        path = destination(trial, PRETRAINED_DIR).with_name("manifest.json")
        manifest = json.loads(path.read_text())
        if "step_budget" not in manifest:
            continue
        mine = trial.run("runs")
        assert mine.identity() == committed_run(manifest).identity(), trial.name
        assert mine.command == shlex.join(["python", "scripts/train.py", *trial.train_args(Path("runs") / trial.name)])
        checked += 1
    assert checked >= 18


def test_later_options_are_what_a_default_run_holds():
    """Every later option's default is the value a run of defaults has there, so a missing key reads as it."""
    default_runs = {
        "landmark": TrainRun("r", LandmarkOptions(), 0, 1),
        "exploration": TrainRun("r", ExplorationOptions(), 0, 1),
    }
    assert set(default_runs) == set(TASKS)
    # kind and init_from are the run's own (every task has them); the rest are each task's.
    owners = {"kind": "landmark", "init_from": "landmark"}
    owners.update({k: t.name for t in TASKS.values() for k in t.later_options})
    assert set(owners) == set(LATER_OPTIONS)
    for key, default in LATER_OPTIONS.items():
        run = default_runs[owners[key]]
        own = {"kind": run.kind, "init_from": run.init_from}
        value: object = {**own, **run.task.identity(run.options, 0, dataclasses.asdict(run.settings))}
        for part in key.split("."):
            value = value[part]
        assert value == default, key
        assert key.split(".")[-1] not in json.dumps(run.identity()), key


def test_an_identity_from_before_the_later_options_matches_and_another_kind_does_not():
    landmark = TrainRun("r", LandmarkOptions(landmark_counts=(2, 3)), 0, 1).identity()
    explicit = {**landmark, "kind": "landmark", "count_sampling": "episode", "count_input": False}
    assert "kind" not in landmark and run_differences(explicit, landmark) == []
    step = TrainRun("r", LandmarkOptions(landmark_counts=(2, 3), count_sampling="step"), 0, 1).identity()
    assert run_differences(landmark, step) == [("count_sampling", "episode", "step")]
    joint = TrainRun("r", ExplorationOptions(), 0, 1).identity()
    assert ("kind", "landmark", "exploration") in run_differences(landmark, joint)


def test_make_run_refuses_the_other_tasks_options_and_models():
    with pytest.raises(ValueError, match="--rho are for --task exploration only, not --task landmark"):
        make_run("landmark", {"rho": 0.0}, seed=0, steps=1)
    with pytest.raises(ValueError, match="--count-input are for --task landmark only"):
        make_run("exploration", {"count_input": True}, seed=0, steps=1)
    with pytest.raises(ValueError, match="--model ppo-joint is a model of --task exploration"):
        make_run("landmark", {"model": "ppo-joint"}, seed=0, steps=1)
    with pytest.raises(ValueError, match="task must be one of"):
        make_run("mapping", {}, seed=0, steps=1)
    with pytest.raises(ValueError, match="model must be one of"):
        task_of_model("ppo-x")
    # a switch that is off was not given
    assert make_run("exploration", {"count_input": False}, seed=0, steps=1).kind == "exploration"


def test_make_run_takes_each_tasks_defaults():
    landmark = make_run("landmark", {}, seed=3, steps=10)
    assert landmark.options == LandmarkOptions("ppo-att", TaskConfig.preset(5))
    assert landmark.settings == PPOSettings() and landmark.out == Path("runs/ppo-att/n5/seed3")
    joint = make_run("exploration", {"rho": 1.0}, seed=3, steps=10, settings={"n_epochs": 3})
    assert joint.options == ExplorationOptions(ExplorationConfig(rho=1.0))
    assert joint.settings == dataclasses.replace(get_task("exploration").default_settings, n_epochs=3)
    assert joint.out == Path("runs/ppo-joint/rho1/seed3")


def test_the_loop_and_the_run_folder_name_no_task():
    """The loop reaches a task only through the run's Task: no task module, no task name."""
    for module in ("training.py", "run_folder.py"):
        tree = ast.parse((ROOT / "policies" / module).read_text())
        imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert not [m for m in imported if m and m.startswith("policies.tasks")], module
        strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
        assert not strings & set(TASKS), module


@pytest.mark.slow  # subprocesses or many envs, several seconds: the fast tier keeps its time budget
def test_the_tasks_import_neither_the_loop_nor_the_run():
    loop = ("policies.training", "policies.run", "policies.run_folder")
    code = f"import sys, policies.tasks; print(sorted(m for m in sys.modules if m in {loop!r}))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


def test_long_modules_say_why_they_are_one():
    """A module of policies/, sim/ or perception/ over 500 lines says in its docstring why it is one module."""
    long = []
    for path in sorted(p for package in ("policies", "sim", "perception") for p in (ROOT / package).rglob("*.py")):
        if len(path.read_text().splitlines()) > 500:
            doc = ast.get_docstring(ast.parse(path.read_text())) or ""
            long.append(path.name)
            assert "Why one module:" in doc, f"{path.relative_to(ROOT)}: over 500 lines, no why in its docstring"
    assert "training.py" not in long and len((ROOT / "policies" / "training.py").read_text().splitlines()) <= 300
