"""Sharded evaluation: Ray stays out of the core, shards are self-contained, and the Ray runs equal the serial ones.

The Ray paths run end to end as subprocesses (``scripts/<command>.py --workers 2``) on a
local cluster; they are slow (a cluster start and worker imports each) and marked so.
"""

import argparse
import ast
import importlib.metadata
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import save_untrained_checkpoints

from policies.episodes import episode_document, generate_episode_sets
from policies.experiments import cli, evaluate, sweep, table1, transfer

ROOT = Path(__file__).resolve().parent.parent
CORE = ("sim", "perception", "policies")


def run(script, *args, timeout=600):
    env = {**os.environ, "RAY_DEDUP_LOGS": "0", "RAY_AUTH_MODE": "disabled", "PYTHONWARNINGS": "ignore"}
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def imported_modules(path: Path) -> set[str]:
    """Top-level names of every module a Python file imports (``import x.y``, ``from x import``, ``import_module``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
            "import_module",
            "__import__",
        ):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                names.add(node.args[0].value.split(".")[0])
    return names


def test_layers_point_one_way():
    """sim and perception never import policies, anywhere in a file (inside functions too)."""
    offenders = [
        str(path.relative_to(ROOT))
        for package in ("sim", "perception")
        for path in sorted((ROOT / package).rglob("*.py"))
        if "policies" in imported_modules(path)
    ]
    assert offenders == []
    assert "policies" in imported_modules(ROOT / "policies" / "experiments" / "transfer.py")  # a real import


def test_the_core_never_imports_ray():
    offenders = [
        str(path.relative_to(ROOT))
        for package in CORE
        for path in sorted((ROOT / package).rglob("*.py"))
        if "ray" in imported_modules(path)
    ]
    assert offenders == []
    assert "ray" in imported_modules(ROOT / "scripts" / "active_perception_ray.py")  # the checker sees a real import


def test_recorded_command_leaves_out_the_backend_flags():
    class Flags:
        flags = ("--workers", "--address")

    argv = ["--out", "x", "--workers", "2", "--address=auto", "--landmarks", "3"]
    assert cli.recorded_argv(argv, Flags()) == ["--out", "x", "--landmarks", "3"]
    assert cli.recorded_argv(argv, None) == argv


def registered(monkeypatch, *values, group=cli.BACKENDS):
    """Make ``values`` (``module:attr``) the entry points of ``group``, as an installed distribution would."""
    monkeypatch.syspath_prepend(str(ROOT / "scripts"))  # active_perception_ray, as the wheel installs it
    entries = importlib.metadata.EntryPoints(
        importlib.metadata.EntryPoint(f"b{i}", value, group) for i, value in enumerate(values)
    )
    real = importlib.metadata.entry_points
    monkeypatch.setattr(
        importlib.metadata, "entry_points", lambda **kw: entries if kw.get("group") == group else real(**kw)
    )


def help_text(main, capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    return capsys.readouterr().out


def test_commands_take_the_installed_backend_and_its_flags(monkeypatch, capsys):
    registered(monkeypatch, "active_perception_ray:RayBackend")
    assert type(cli.installed_backend()).__name__ == "RayBackend"
    for main in (transfer.main, evaluate.main, table1.main):
        assert "--workers WORKERS" in help_text(main, capsys)
    registered(monkeypatch, "active_perception_ray:TuneBackend", group=cli.TRIAL_RUNNERS)
    assert "--workers WORKERS" in help_text(sweep.main, capsys)


def test_without_an_installed_backend_commands_have_no_distributed_flags(monkeypatch, capsys, tmp_path):
    registered(monkeypatch)
    assert cli.installed_backend() is None
    assert "--workers WORKERS" not in help_text(evaluate.main, capsys)
    assert evaluate.main(["--workers", "2", "--out", str(tmp_path / "o")]) == 2
    assert "--workers" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_backend_that_cannot_load_is_one_line(monkeypatch, capsys, tmp_path):
    registered(monkeypatch, "no_such_backend_module:Backend")
    assert evaluate.main(["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no_such_backend_module:Backend" in err and "reinstall" in err


def test_workers_without_ray_name_the_extra(monkeypatch, capsys, tmp_path, checkpoints, episodes):
    registered(monkeypatch, "active_perception_ray:RayBackend")
    monkeypatch.setitem(sys.modules, "ray", None)  # an install without the extra: import ray fails
    args = ["--episodes", str(episodes), "--models", "ppo-att", "--checkpoints", str(checkpoints), "--landmarks", "3"]
    assert evaluate.main([*args, "--workers", "2", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and cli.DISTRIBUTED_EXTRA in err and "active-perception[distributed]" in err
    assert not (tmp_path / "o").exists()


def test_a_trial_runner_runs_only_when_its_flags_are_given():
    class Runner:
        flags = cli.DISTRIBUTED_FLAGS

    assert not cli.flags_given(None, argparse.Namespace(workers=2))
    assert not cli.flags_given(Runner(), argparse.Namespace(workers=None, address=None))
    assert cli.flags_given(Runner(), argparse.Namespace(workers=None, address="auto"))
    assert cli.flags_given(Runner(), argparse.Namespace(workers=2, address=None))


def test_table1_shards_are_self_contained_and_merge_in_any_order(tmp_path, checkpoints, episodes):
    """Planner rows are whole, learned rows split by seed model; shards pickle; merge does not depend on order."""
    args = table1.build_parser().parse_args(
        ["--episodes", str(episodes), "--out", str(tmp_path / "o"), "--checkpoints", str(checkpoints)]
        + ["--methods", "ppo-att", "random", "greedy", "--landmarks", "3", "--noise", "without"]
    )
    plan = table1.plan_jobs(args)
    shards = table1.plan_shards(plan, args)
    assert [(s.method, s.indices) for s in shards] == [
        ("ppo-att", range(0, 2)),
        ("ppo-att", range(2, 4)),
        ("ppo-att", range(4, 6)),
        ("greedy", range(0, 6)),
        ("random", range(0, 6)),
    ]
    assert [s.timed for s in shards[:3]] == [(0, 1), (2,), ()]
    for shard in shards:
        assert pickle.loads(pickle.dumps(shard)) == shard
    partials = [table1.run_shard(s) for s in shards]
    forward = table1.merge(plan.jobs, shards, partials)
    backward = table1.merge(plan.jobs, shards[::-1], partials[::-1])
    for a, b in zip(forward, backward, strict=True):
        assert [r.summary() for r in a.results] == [r.summary() for r in b.results]
        assert a.single_s == b.single_s
    # The shards of a row reproduce the unsplit protocol run.
    results, _ = table1.run_job(plan.jobs[0], plan.models, args)
    assert [r.summary() for r in results] == [r.summary() for r in forward[0].results]


def test_evaluate_shards_follow_the_protocol(tmp_path, checkpoints, episodes):
    args = evaluate.build_parser().parse_args(
        ["--episodes", str(episodes), "--models", "ppo-att", "--checkpoints", str(checkpoints), "--landmarks", "3"]
    )
    jobs = evaluate.plan(args)
    shards = evaluate.plan_shards(jobs)
    assert [(s.checkpoint.parent.name, s.indices) for s in shards] == [
        ("seed0", range(0, 2)),
        ("seed10", range(2, 4)),
        ("seed100", range(4, 6)),
    ]
    assert all(pickle.loads(pickle.dumps(s)) == s for s in shards)


def test_transfer_planning_builds_no_mujoco_env(monkeypatch, tmp_path):
    """The process that plans and merges never creates a GL context: only shards build MuJoCo envs."""
    from policies.experiments import transfer

    def forbidden(*_, **__):
        raise AssertionError("the driver built a MuJoCo env")

    monkeypatch.setattr(transfer, "LandmarkLocalizationMuJoCoEnv", forbidden)
    root = tmp_path / "models"
    save_untrained_checkpoints(root, {"ppo-att": "ppo-att"}, fov_shape="square")
    episodes = tmp_path / "episodes.json"
    episodes.write_text(json.dumps(episode_document(generate_episode_sets([3], 7, seed=3))))
    args = transfer.build_parser().parse_args(
        ["--episodes", str(episodes), "--models", str(root / "ppo-att"), "--chunk-episodes", "2"]
    )
    jobs = transfer.plan(args)
    shards = transfer.plan_shards(jobs, None, ("ideal",), args.chunk_episodes, video=True, envs=("2d", "mujoco"))
    assert isinstance(shards[0], transfer.VideoShard) and shards[0].fidelity == "ideal"
    chunks = [range(0, 2), range(2, 4), range(4, 5), range(5, 7)]  # seed models own episodes 0-1, 2-4, 5-6
    assert [(s.env, s.fidelity, s.indices) for s in shards[1:]] == [("mujoco", "ideal", c) for c in chunks] + [
        ("2d", None, c) for c in chunks
    ]
    assert all(pickle.loads(pickle.dumps(s)) == s for s in shards)


@pytest.mark.slow  # end to end through a subprocess: seconds of start-up
def test_bad_workers_flag_is_one_line(tmp_path, episodes):
    res = run("evaluate.py", "--episodes", episodes, "--workers", "0", "--out", tmp_path / "o")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "--workers" in res.stderr
    assert not (tmp_path / "o").exists()


def serial_and_sharded(tmp_path, script, *args):
    """Run ``script`` serially and with ``--workers 2`` into the same folder; both results.json, as bytes."""
    out = tmp_path / "out"
    serial = run(script, *args, "--out", out)
    assert serial.returncode == 0, serial.stderr
    first = (out / "results.json").read_bytes()
    sharded = run(script, *args, "--out", out, "--workers", "2")
    assert sharded.returncode == 0, sharded.stderr
    return first, (out / "results.json").read_bytes(), out


@pytest.mark.slow
def test_sharded_evaluate_equals_the_serial_run(tmp_path, checkpoints, episodes):
    args = ("--episodes", episodes, "--models", "ppo-att", "ppo-mlp", "--landmarks", "3", "--checkpoints", checkpoints)
    serial, sharded, out = serial_and_sharded(tmp_path, "evaluate.py", *args)
    assert serial == sharded
    assert len(json.loads(serial)["results"]) == 2 and (out / "trajectories_ppo-mlp_n3.png").is_file()


@pytest.mark.slow
def test_sharded_table1_equals_the_serial_run(tmp_path, checkpoints, episodes):
    args = (
        "--episodes", episodes, "--checkpoints", checkpoints, "--landmarks", "3", "--skip-missing",
        "--methods", "ppo-att", "ppo-mlp", "random", "greedy", "icr", "oracle",
        "--icr-iterations", "3", "--cem-samples", "20", "--cem-populations", "2", "--cem-iterations", "2",
    )  # fmt: skip
    serial, sharded, _ = serial_and_sharded(tmp_path, "reproduce_table1.py", *args)
    assert serial == sharded
    assert b"--workers" not in sharded and len(json.loads(sharded)["results"]) == 12


@pytest.mark.slow
def test_sharded_transfer_equals_the_serial_run(tmp_path):
    root = tmp_path / "models"
    save_untrained_checkpoints(root, {"ppo-att": "ppo-att"}, fov_shape="square")
    episodes = tmp_path / "episodes.json"
    document = episode_document(generate_episode_sets([3], 4, seed=3))
    document["configs"]["3"]["horizon"] = 6
    episodes.write_text(json.dumps(document))
    args = ("--episodes", episodes, "--models", root / "ppo-att", "--chunk-episodes", "1")
    serial, sharded, out = serial_and_sharded(tmp_path, "transfer_eval.py", *args)
    assert serial == sharded
    assert (out / "episode_n3.mp4").stat().st_size > 1000
