"""Sweep files (parse, check, expand), the serial sweep, and scripts/sweep.py on Ray Tune.

The Tune tests are slow: they share one local Ray cluster of 2 CPUs (started once for
the module, ``--address``) and run ``scripts/sweep.py`` as subprocesses on tiny budgets.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from policies import sweeps
from policies.experiments import sweep as sweep_cli
from policies.run import TrainRun
from policies.sweeps import SweepError, load_sweep, parse_sweep
from policies.tasks.landmark import LandmarkOptions, training_task
from policies.training import train

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "RAY_DEDUP_LOGS": "0", "RAY_AUTH_MODE": "disabled", "PYTHONWARNINGS": "ignore"}

TINY_PPO = """
[ppo]
torch_threads = 1
n_envs = 4
n_steps = 32
batch_size = 64
n_epochs = 1
eval_every = 256
eval_episodes = 4
checkpoint_every = 128
"""


def tiny_sweep(path, steps=512, seeds="[0, 1]", name="tiny", max_failures=1):
    text = f'[sweep]\nname = "{name}"\nsteps = {steps}\nmax_failures = {max_failures}\n{TINY_PPO}\n'
    text += f'[[family]]\nname = "att"\nmodel = "ppo-att"\nlandmarks = 3\nseeds = {seeds}\n'
    path.write_text(text)
    return path


def run_sweep(*args, timeout=600):
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "sweep.py"), *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV,
    )


BASE = {"sweep": {"name": "s", "steps": 128}, "family": [{"name": "f", "model": "ppo-att", "landmarks": [3]}]}


def with_(**changes):
    data = json.loads(json.dumps(BASE))
    for where, value in changes.items():
        table, key = where.split("__")
        target = data["family"][0] if table == "family" else data.setdefault(table, {})
        target[key] = value
    return data


# -- the file --------------------------------------------------------------------------------
def test_committed_sweep_files_parse():
    for path in sorted((ROOT / "scripts" / "sweeps").glob("*.toml")):
        assert load_sweep(path).trials, path
    pretrained = load_sweep(ROOT / "scripts" / "sweeps" / "pretrained.toml")
    names = [t.name for t in pretrained.trials]
    assert len(names) == 7 * 9 + 3 + 3 + 6 and "ppo-att-mixed/n3-4-5-6-7-8/seed10" in names
    assert {t.task.get("sensor_model") for t in pretrained.trials if t.family == "ppo-att-twin-harsh"} == {"harsh"}
    square = next(t for t in pretrained.trials if t.family == "ppo-att-square")
    run = square.run("runs")
    assert (
        run.options.task.sensor.fov_shape == "square"
        and run.settings.torch_threads == 1
        and run.total_steps == 1_000_000
    )
    assert run.command.startswith("python scripts/train.py --model ppo-att --landmarks 3 --seed 0")


def test_joint_families_rebuild_the_committed_joint_runs():
    """pretrained.toml's ppo-joint trials build the run of each committed manifest's command."""
    import dataclasses
    import shlex

    from policies.experiments.train import parse_args, run_from_args
    from policies.experiments.train_pretrained import destination

    pretrained = load_sweep(ROOT / "scripts" / "sweeps" / "pretrained.toml")
    joint = [t for t in pretrained.trials if t.model == "ppo-joint"]
    assert len(joint) == 6
    for trial in joint:
        dest = destination(trial, ROOT / "policies" / "pretrained")
        assert dest.parent.name == f"seed{trial.seed}" and dest.parent.parent.name == trial.family
        manifest = json.loads(dest.with_name("manifest.json").read_text())
        mine = trial.run("runs")
        recorded = run_from_args(parse_args(shlex.split(manifest["command"])[2:]), manifest["command"])
        assert mine.kind == recorded.kind == "exploration" and mine.model == "ppo-joint"
        assert dataclasses.asdict(mine.options.task) == dataclasses.asdict(recorded.options.task)
        assert mine.identity()["task"] == manifest["task"]  # later switches, when off, are not in it
        assert mine.settings == recorded.settings and dataclasses.asdict(mine.settings) == manifest["settings"]
        assert mine.options.network == recorded.options.network
        assert mine.command.startswith("python scripts/train.py --task exploration --landmarks 5 --seed")


@pytest.mark.parametrize(
    ("family", "match"),
    [
        ({"model": "ppo-joint", "task": {"motion_noise": 0.2}}, "not options of the exploration task"),
        ({"model": "ppo-att", "task": {"rho": 0.2}}, "not options of the landmark task"),
        ({"model": "ppo-joint", "landmarks": [[3, 5]]}, "one landmark count"),
        ({"model": "ppo-joint", "task": {"rho": 1.5}}, "rho"),
    ],
)
def test_joint_family_options_are_checked(family, match):
    data = with_(**{f"family__{k}": v for k, v in family.items()})
    with pytest.raises(SweepError, match=match):
        parse_sweep(data)


def test_experiment_name_follows_the_trials_and_their_budget():
    from dataclasses import replace

    from policies.experiments.sweep import experiment_name

    trials = parse_sweep(with_(family__seeds=[0, 10])).trials
    name = experiment_name(trials)
    assert name.startswith("tune-") and name == experiment_name(parse_sweep(with_(family__seeds=[0, 10])).trials)
    assert experiment_name(trials[:1]) != name
    assert experiment_name([replace(t, steps=t.steps + 1) for t in trials]) != name


def test_grid_expands_every_combination_with_names_of_what_varies():
    data = with_(family__seeds=[0, 10], family__landmarks=[3, [3, 5]], ppo__learning_rate=[1e-3, 2e-3])
    data["task"] = {"motion_noise": 0.2}
    trials = parse_sweep(data).trials
    assert len(trials) == 8
    assert trials[0].name == "f/n3/seed0/learning_rate=0.001"
    assert trials[-1].name == "f/n3-5/seed10/learning_rate=0.002" and trials[-1].landmarks == (3, 5)
    assert all(t.task == {"motion_noise": 0.2} for t in trials)
    run = trials[-1].run("runs")
    assert (
        run.options.landmark_counts == (3, 5)
        and run.settings.learning_rate == 2e-3
        and run.options.task.motion_noise == 0.2
    )


def test_random_search_is_seeded_and_within_bounds():
    data = with_(ppo__learning_rate={"loguniform": [1e-4, 1e-2]}, ppo__n_epochs={"randint": [2, 5]})
    data["sweep"] |= {"search": "random", "samples": 5, "seed": 3}
    first, again = parse_sweep(data).trials, parse_sweep(data).trials
    assert first == again and len(first) == 5 and len({t.name for t in first}) == 5
    assert all(1e-4 <= t.ppo["learning_rate"] <= 1e-2 and 2 <= t.ppo["n_epochs"] < 5 for t in first)
    data["sweep"]["seed"] = 4
    assert parse_sweep(data).trials != first


def test_a_family_fine_tunes_the_committed_model_of_its_count_and_seed_for_its_own_steps():
    data = with_(family__init_from="ppo-att-square", family__steps=4096, family__seeds=[10], family__landmarks=[5])
    (trial,) = parse_sweep(data).trials
    source = ROOT / "policies" / "pretrained" / "ppo-att-square" / "n5" / "seed10" / "model.zip"
    assert trial.steps == 4096 and trial.init_model == source
    run = trial.run("runs")
    assert run.init_from == source and run.total_steps == 4096
    # The command names the committed model as a checkout does, so it reruns anywhere.
    assert "--init-from policies/pretrained/ppo-att-square/n5/seed10/model.zip" in run.command
    assert run.identity()["init_from"] == TrainRun("r", run.options, 10, 1, init_from=source).identity()["init_from"]
    (plain,) = parse_sweep(with_(family__seeds=[10], family__landmarks=[5])).trials
    assert plain.init_model is None and plain.steps == 128 and "init_from" not in plain.run("runs").identity()


@pytest.mark.parametrize(
    "data, message",
    [
        (with_(sweep__stepz=5), "sweep.stepz: unknown key"),
        (with_(ppo__learning_rat=1e-3), "ppo.learning_rat: unknown key"),
        (with_(family__taks={}), "family[0].taks: unknown key"),
        (with_(ppo__learning_rate=[]), "ppo.learning_rate: empty list"),
        (with_(family__seeds=[]), "family[0].seeds: empty list"),
        (with_(family__landmarks=[]), "family[0].landmarks: empty list"),
        (with_(ppo__n_envs=8.0), "ppo.n_envs: must be an integer, got 8.0"),
        (with_(ppo__n_envs="8"), "ppo.n_envs: must be an integer"),
        (with_(sweep__steps="1e5"), "sweep.steps: must be an integer"),
        (with_(task__fov_shape="hexagon"), "must be one of"),
        (with_(ppo__n_envs=0), "n_envs"),
        (with_(family__model="ppo-lstm"), "family[0].model: must be one of"),
        (with_(ppo__learning_rate={"uniform": [0.1, 0.2]}), 'needs [sweep] search = "random"'),
        ({"sweep": {"name": "s", "steps": 1}}, "family: needs at least one [[family]]"),
        ({"family": []}, "missing table [sweep]"),
        (with_(family__init_from="ppo-att-nonesuch"), "family[0].init_from: no committed family 'ppo-att-nonesuch'"),
        (with_(family__init_from="ppo-att", family__landmarks=[4]), "--init-from"),
        (with_(family__steps=0), "family[0].steps: must be an integer >= 1"),
    ],
)
def test_bad_sweep_files_are_one_line_errors_naming_the_key(data, message):
    with pytest.raises(SweepError) as info:
        parse_sweep(data, "bad.toml")
    text = str(info.value)
    assert text.startswith("bad.toml: ") and message in text and "\n" not in text


@pytest.mark.slow  # end to end, several seconds: the fast tier keeps its time budget
def test_bad_sweep_file_exits_2_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.toml"
    family = '[[family]]\nname = "f"\nmodel = "ppo-att"\nlandmarks = 3\n'
    bad.write_text('[sweep]\nname = "b"\nsteps = 100\n[ppo]\nlearning_rate = []\n' + family)
    started = time.perf_counter()
    res = run_sweep(bad, "--out", tmp_path / "out")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "ppo.learning_rate: empty list" in res.stderr
    assert not (tmp_path / "out").exists() and "Ray" not in res.stdout + res.stderr
    assert time.perf_counter() - started < 60
    bad.write_text("[sweep\n")
    res = run_sweep(bad, "--out", tmp_path / "out")
    assert res.returncode == 2 and "not a TOML file" in res.stderr and res.stderr.count("\n") == 1


def test_on_validation_hook_sees_every_validation(tmp_path):
    settings = sweeps.with_overrides(
        sweeps.PPOSettings(), n_envs=4, n_steps=32, batch_size=64, n_epochs=1, eval_every=256, eval_episodes=2,
        checkpoint_every=128, torch_threads=1,
    )  # fmt: skip
    seen = []
    run = TrainRun(tmp_path / "run", LandmarkOptions("ppo-att", training_task([3])), 0, 512, settings)
    manifest = train(run, progress_bar=False, log_tensorboard=False, on_validation=lambda s, score: seen.append(s))
    assert seen == [256, 512] and manifest["final_validation"]["steps"] == 512


def test_serial_sweep_writes_its_table_and_a_rerun_resumes_nothing(tmp_path, capsys):
    config = tiny_sweep(tmp_path / "tiny.toml", steps=256, seeds="[0]")
    out = tmp_path / "out"
    assert sweep_cli.main([str(config), "--out", str(out)]) == 0
    document = json.loads((out / "results.json").read_text())
    (row,) = document["trials"]
    assert row["status"] == "complete" and row["steps"] == 256 and row["curve"][-1][0] == 256
    assert "| att/n3/seed0 | complete | 256 |" in (out / "results.md").read_text()
    assert (out / "curves.png").stat().st_size > 1000
    assert sweep_cli.main([str(config), "--out", str(out)]) == 0
    attempts = (out / "runs" / "att" / "n3" / "seed0" / "attempts.jsonl").read_text().splitlines()
    assert [json.loads(a)["from_steps"] for a in attempts] == [0, 256]


def test_results_table_of_hand_built_rows():
    sweep = parse_sweep(with_(family__seeds=[0, 1]))
    rows = [
        {"trial": "f/n3/seed0", "family": "f", "status": "complete", "steps": 128, "best_reward": 1.5,
         "best_steps": 128, "final_reward": 1.5, "final_mae": 0.4, "wall_s": 3.0},
        {"trial": "f/n3/seed1", "family": "f", "status": "pending", "steps": 0, "best_reward": None,
         "best_steps": None, "final_reward": None, "final_mae": None, "wall_s": None},
    ]  # fmt: skip
    table = sweeps.results_markdown(sweep, rows)
    assert "| f/n3/seed0 | complete | 128 | 1.50 (128) | 1.50 | 0.400 | 3 |" in table
    assert "| f/n3/seed1 | pending | 0 | — | — | — | — |" in table


# -- on Ray Tune -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local Ray head of 2 CPUs for the module's sweeps; stopped by its own process group."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray = Path(sys.executable).with_name("ray")
    log = open(tmp_path_factory.mktemp("ray") / "head.log", "w")
    head = subprocess.Popen(
        [str(ray), "start", "--head", "--block", "--num-cpus", "2", "--include-dashboard", "false",
         "--object-store-memory", str(200 * 1024**2), "--port", str(port), "--disable-usage-stats"],
        stdout=log, stderr=subprocess.STDOUT, env=ENV, start_new_session=True,
    )  # fmt: skip
    address = f"127.0.0.1:{port}"
    deadline = time.time() + 120
    while time.time() < deadline:
        probe = subprocess.run(
            [sys.executable, "-c", f"import ray; ray.init(address={address!r}); print(ray.cluster_resources())"],
            capture_output=True, text=True, env=ENV,
        )  # fmt: skip
        if probe.returncode == 0:
            break
        assert head.poll() is None, "ray start exited"
        time.sleep(2)
    else:
        pytest.fail("the Ray head did not come up")
    yield address
    os.killpg(head.pid, signal.SIGTERM)
    try:
        head.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(head.pid, signal.SIGKILL)
    log.close()


@pytest.mark.slow
def test_two_trial_sweep_on_tune_writes_its_table(tmp_path, cluster):
    config = tiny_sweep(tmp_path / "tiny.toml")
    out = tmp_path / "out"
    res = run_sweep(config, "--out", out, "--address", cluster)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    rows = json.loads((out / "results.json").read_text())["trials"]
    assert [(r["trial"], r["status"], r["steps"]) for r in rows] == [
        ("att/n3/seed0", "complete", 512),
        ("att/n3/seed1", "complete", 512),
    ]
    assert all(len(r["curve"]) == 2 for r in rows) and (out / "curves.png").is_file()
    table = (out / "results.md").read_text()
    assert "att/n3/seed0 | complete" in table and "att/n3/seed1 | complete" in table
    # The same command again restores the Tune experiment, whose trials are done: no trial starts.
    res = run_sweep(config, "--out", out, "--address", cluster)
    assert res.returncode == 0 and "restoring the sweep's Tune experiment" in res.stdout
    attempts = (out / "runs" / "att" / "n3" / "seed0" / "attempts.jsonl").read_text().splitlines()
    assert [json.loads(a)["from_steps"] for a in attempts] == [0]


def wait_for_checkpoint(run_dir, proc, timeout=300):
    """The pid of the process training ``run_dir`` once its first checkpoint exists."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        attempts = run_dir / "attempts.jsonl"
        if (run_dir / "checkpoint.zip").is_file() and attempts.is_file():
            return json.loads(attempts.read_text().splitlines()[-1])["pid"]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    pytest.fail("no checkpoint appeared")


@pytest.mark.slow
def test_a_killed_worker_resumes_its_trial_from_the_checkpoint(tmp_path, cluster):
    config = tiny_sweep(tmp_path / "long.toml", steps=8192, seeds="[0]", name="long", max_failures=2)
    out = tmp_path / "out"
    run_dir = out / "runs" / "att" / "n3" / "seed0"
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "sweep.py"), str(config), "--out", str(out), "--address", cluster],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    worker = wait_for_checkpoint(run_dir, proc)
    os.kill(worker, signal.SIGKILL)  # the Tune trial's worker process, as a crashed node would
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stdout[-3000:] + stderr[-3000:]
    attempts = [json.loads(line) for line in (run_dir / "attempts.jsonl").read_text().splitlines()]
    assert len(attempts) == 2 and attempts[1]["pid"] != worker and attempts[1]["from_steps"] > 0
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["steps"] == 8192
    (row,) = json.loads((out / "results.json").read_text())["trials"]
    assert row["status"] == "complete"


@pytest.mark.slow
def test_a_restarted_sweep_resumes_its_trials(tmp_path, cluster):
    """The sweep's own process killed mid-trial: the same command restores Tune's experiment and resumes."""
    config = tiny_sweep(tmp_path / "long.toml", steps=8192, seeds="[0]", name="restart")
    out = tmp_path / "out"
    run_dir = out / "runs" / "att" / "n3" / "seed0"
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "sweep.py"), str(config), "--out", str(out), "--address", cluster],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV,
    )  # fmt: skip
    wait_for_checkpoint(run_dir, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    res = run_sweep(config, "--out", out, "--address", cluster)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    attempts = [json.loads(line) for line in (run_dir / "attempts.jsonl").read_text().splitlines()]
    assert attempts[-1]["from_steps"] > 0
    assert json.loads((run_dir / "manifest.json").read_text())["steps"] == 8192


@pytest.mark.slow
@pytest.mark.training
def test_train_pretrained_runs_its_sweep_file_on_tune_and_exports(tmp_path, cluster):
    runs, dest = tmp_path / "runs", tmp_path / "pretrained"
    argv = ["--groups", "ppo-mlp", "--landmarks", "3", "--seeds", "0", "--steps", "2048", "--torch-threads", "1"]
    command = [sys.executable, str(ROOT / "scripts" / "train_pretrained.py"), *argv, "--runs", str(runs)]
    res = subprocess.run(
        [*command, "--dest", str(dest), "--address", cluster], cwd=ROOT, capture_output=True, text=True, env=ENV,
        timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    manifest = json.loads((dest / "ppo-mlp" / "n3" / "seed0" / "manifest.json").read_text())
    assert manifest["steps"] == 2048 and manifest["settings"]["torch_threads"] == 1
    assert manifest["exported_from"] == str(runs / "ppo-mlp" / "n3" / "seed0" / "model.zip")
