"""One writer per folder, no data loss, no hang, no litter (issue 21).

Locks are tested with real second processes; the slow cases run ``scripts/train.py``
and ``scripts/sweep.py`` as subprocesses (two trainings on one run folder, a SIGKILLed
sweep driver on its own local Ray cluster).
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import pytest
from stable_baselines3 import PPO

from policies.experiments import cli, reaper
from policies.experiments import sweep as sweep_cli
from policies.experiments import train as train_cli
from policies.settings import PPOSettings
from policies.sweeps import Trial
from sim.io import (
    LOCK_FILE,
    OUTPUT_MARKER,
    FolderBusy,
    folder_lock,
    output_lock,
    remove_stale_stages,
    staged_dir,
    temp_sibling,
)

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "RAY_DEDUP_LOGS": "0", "RAY_AUTH_MODE": "disabled", "PYTHONWARNINGS": "ignore"}
BAD_ADDRESS_LIMIT_S = 30
"""A --address where no Ray head answers must fail within this many seconds."""

SETTINGS = PPOSettings(
    n_envs=4, n_steps=16, batch_size=64, n_epochs=1, eval_every=192, eval_episodes=4, checkpoint_every=64,
    torch_threads=1,
)  # fmt: skip


def hold(lock: Path) -> subprocess.Popen:
    """A second process that holds ``lock`` (via :func:`sim.io.folder_lock`) until killed."""
    code = (
        "import sys, time\nfrom sim.io import folder_lock\n"
        f"with folder_lock({str(lock)!r}):\n    print('held', flush=True)\n    time.sleep(600)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True, env=ENV)
    assert proc.stdout.readline().strip() == "held"
    return proc


def stop(proc: subprocess.Popen) -> None:
    proc.kill()
    proc.wait(timeout=30)


def train_argv(out: Path, steps: int) -> list[str]:
    argv = ["--model", "ppo-att", "--landmarks", "3", "--steps", str(steps), "--out", str(out), "--no-progress"]
    for name, value in asdict(SETTINGS).items():
        argv += ["--" + name.replace("_", "-"), str(value)]
    return argv


# -- the lock --------------------------------------------------------------------------------
def test_a_held_lock_names_its_pid_and_a_dead_holders_lock_is_taken_over(tmp_path):
    lock = tmp_path / LOCK_FILE
    holder = hold(lock)
    try:
        with pytest.raises(FolderBusy, match=f"in use by process {holder.pid}") as busy:
            with folder_lock(lock, tmp_path, "run folder"):
                pass
        assert busy.value.pid == holder.pid and str(tmp_path) in str(busy.value)
    finally:
        stop(holder)  # SIGKILL: the kernel drops its lock, its file stays
    assert lock.read_text().strip() == str(holder.pid)
    with folder_lock(lock) as held:
        assert held.read_text().strip() == str(os.getpid())
        with folder_lock(lock):  # the same process again: nested, not refused
            pass
        assert lock.is_file()
    assert not lock.exists()  # let go: removed


def test_every_staged_output_has_one_writer(tmp_path):
    """staged_dir itself holds the output lock: commands that stage their folder directly are covered too."""
    out = tmp_path / "render"
    holder = hold(output_lock(out))
    try:
        with pytest.raises(FolderBusy, match=f"in use by process {holder.pid}"), staged_dir(out):
            pass
        assert not out.exists()
    finally:
        stop(holder)
    with staged_dir(out) as stage:
        (stage / "a.txt").write_text("a")
    assert (out / "a.txt").read_text() == "a" and not output_lock(out).exists()


def test_remove_stale_stages_takes_only_the_folders_own(tmp_path):
    final = tmp_path / "out"
    mine = [temp_sibling(final), temp_sibling(final, ".old")]
    others = [temp_sibling(tmp_path / "out.v2"), temp_sibling(tmp_path / "outer"), tmp_path / "out2"]
    for p in mine + others:
        p.mkdir()
    assert sorted(remove_stale_stages(final)) == sorted(mine)
    assert all(p.is_dir() for p in others)


def test_output_lock_lies_beside_the_folder_and_leaves_the_marker_logic_alone(tmp_path):
    final = tmp_path / "out"
    with staged_dir(final) as stage:
        (stage / "a.txt").write_text("1")
    with cli.hold_output(final):
        assert output_lock(final).is_file() and output_lock(final).parent == tmp_path
        with staged_dir(final) as stage:  # replacing the folder while its lock is held
            (stage / "b.txt").write_text("2")
    assert sorted(p.name for p in final.iterdir()) == [OUTPUT_MARKER, "b.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_an_evaluation_output_in_use_is_refused_at_once(tmp_path, checkpoints, episodes, capsys):
    from policies.experiments import evaluate

    out = tmp_path / "eval"
    holder = hold(output_lock(out))
    try:
        argv = ["--episodes", str(episodes), "--models", "ppo-att", "--checkpoints", str(checkpoints)]
        assert evaluate.main([*argv, "--landmarks", "3", "--out", str(out)]) == 2
    finally:
        stop(holder)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"output folder {out} is in use by process {holder.pid}" in err
    assert not out.exists() and not list(tmp_path.glob(".tmp-*"))


# -- signals and litter in the shared runner ---------------------------------------------------
@pytest.mark.parametrize(("stop_it", "code", "name"), [("sigint", 130, "Ctrl-C"), ("sigterm", 143, "SIGTERM")])
def test_a_stopped_command_prints_one_line_and_leaves_no_staging_folder(tmp_path, capsys, stop_it, code, name):
    out = tmp_path / "out"
    with staged_dir(out) as stage:
        (stage / "old.txt").write_text("old")
    temp_sibling(out).mkdir()  # what a SIGKILLed earlier run left
    parser = cli.Parser()
    parser.add_argument("--out", type=Path)

    def run(jobs, args, stage, executor):
        (stage / "new.txt").write_text("partial")
        if stop_it == "sigint":
            raise KeyboardInterrupt
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises before this ends
        raise AssertionError("SIGTERM did not stop the command")

    result = cli.run_command(parser, ["--out", str(out)], None, lambda args: None, run)
    assert result == (code, None, None)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and name in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no stage, no lock, the stale stage gone
    assert (out / "old.txt").read_text() == "old" and not (out / "new.txt").exists()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


# -- no data loss ------------------------------------------------------------------------------
def test_train_refuses_a_finished_model_without_checkpoint(tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(ROOT / "policies" / "pretrained" / "ppo-att" / "n3" / "seed0", out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert train_cli.main(train_argv(out, 64)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds a finished model" in err and "--fresh" in err and str(out) in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_train_in_a_folder_in_use_is_refused_and_touches_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    holder = hold(out / LOCK_FILE)
    try:
        assert train_cli.main(train_argv(out, 64)) == 2
    finally:
        stop(holder)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"run folder {out} is in use by process {holder.pid}" in err
    assert [p.name for p in out.iterdir()] == [LOCK_FILE]  # the dead holder's file only


TINY_SWEEP = (
    '[sweep]\nname = "w"\nsteps = 64\n[ppo]\ntorch_threads = 1\nn_envs = 4\nn_steps = 16\nbatch_size = 64\n'
    "n_epochs = 1\neval_every = 64\neval_episodes = 2\ncheckpoint_every = 64\n"
    '[[family]]\nname = "att"\nmodel = "ppo-att"\nlandmarks = 3\n'
)


def test_sweep_refuses_a_folder_of_other_files_and_one_in_use(tmp_path, capsys):
    config = tmp_path / "w.toml"
    config.write_text(TINY_SWEEP)
    out = tmp_path / "mine"
    out.mkdir()
    (out / "results.json").write_text('{"mine": 1}\n')
    assert sweep_cli.main([str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"sweep folder {out} already holds files" in err and "--out" in err
    assert [p.name for p in out.iterdir()] == ["results.json"] and (out / "results.json").read_text() == '{"mine": 1}\n'

    busy = tmp_path / "busy"
    busy.mkdir()
    holder = hold(busy / LOCK_FILE)
    try:
        assert sweep_cli.main([str(config), "--out", str(busy)]) == 2
    finally:
        stop(holder)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"sweep folder {busy} is in use by process {holder.pid}" in err
    assert [p.name for p in busy.iterdir()] == [LOCK_FILE]


def test_a_trial_name_outside_the_sweep_folder_is_refused(tmp_path, capsys):
    bad = Trial("../../../x", "att", "ppo-att", (3,), 0, 64)
    with pytest.raises(ValueError, match=r"trial name '\.\./\.\./\.\./x' would write outside"):
        sweep_cli.train_trial(bad, tmp_path / "a" / "b" / "runs")
    assert list(tmp_path.iterdir()) == []
    config = tmp_path / "bad.toml"
    config.write_text(TINY_SWEEP.replace('name = "att"', 'name = "../../../x"'))
    assert sweep_cli.main([str(config), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(config) in err and "../../../x" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


# -- no hang -----------------------------------------------------------------------------------
@pytest.mark.slow  # the command's imports (torch, SB3, Ray) take 5-15 s on a loaded machine; the probe is instant
def test_a_sweep_at_an_address_without_ray_fails_fast(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free once closed: nothing listens there
    config = tmp_path / "w.toml"
    config.write_text(TINY_SWEEP)
    started = time.perf_counter()
    res = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "sweep.py"), str(config), "--out", str(tmp_path / "out"),
         "--address", f"127.0.0.1:{port}"],
        cwd=ROOT, capture_output=True, text=True, env=ENV, timeout=2 * BAD_ADDRESS_LIMIT_S,
    )  # fmt: skip
    assert time.perf_counter() - started < BAD_ADDRESS_LIMIT_S
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert f"--address 127.0.0.1:{port}" in res.stderr and "Traceback" not in res.stderr


# -- no litter: the reaper -----------------------------------------------------------------------
def test_the_reaper_kills_what_it_was_given_once_its_pipe_closes():
    sleeper = subprocess.Popen(["sleep", "600"])
    try:
        processes = [(sleeper.pid, reaper.start_time(sleeper.pid))]
        watch = reaper.start(processes)
        time.sleep(0.2)
        assert sleeper.poll() is None  # the pipe is open: nothing happens
        watch.stdin.close()
        assert watch.wait(timeout=30) == 0
        assert sleeper.wait(timeout=30) == -signal.SIGKILL
        assert reaper.reap(processes) == []  # gone: a reused pid would not match its start time
    finally:
        sleeper.kill()
        sleeper.wait()


# -- slow: real processes end to end --------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.training
def test_two_trainings_on_one_run_folder_the_second_refused_the_first_intact(tmp_path):
    out = tmp_path / "run"
    steps = 16384  # long enough to outlast the second process's start-up (imports take seconds)
    command = [sys.executable, str(ROOT / "scripts" / "train.py"), *train_argv(out, steps)]
    first = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    deadline = time.time() + 120
    while not ((out / LOCK_FILE).is_file() and (out / LOCK_FILE).read_text().strip()):
        assert first.poll() is None and time.time() < deadline, first.communicate()
        time.sleep(0.05)
    started = time.perf_counter()
    second = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, env=ENV, timeout=120)
    assert second.returncode == 2 and second.stderr.count("\n") == 1, second.stderr
    assert f"in use by process {first.pid}" in second.stderr and time.perf_counter() - started < 60
    stdout, stderr = first.communicate(timeout=300)
    assert first.returncode == 0 and "complete:" in stdout, stderr
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.zip", "manifest.json", "model.zip", "tb"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["steps"] == steps and PPO.load(out / "model.zip", device="cpu").num_timesteps > 0
    events = [p for p in (out / "tb").rglob("*") if p.is_file()]
    assert len(events) == 1, events  # one run's events only


@pytest.mark.slow
def test_a_sigkilled_sweep_driver_leaves_no_ray_process_and_resumes(tmp_path):
    config = tmp_path / "long.toml"
    config.write_text(TINY_SWEEP.replace("steps = 64", "steps = 8192").replace("eval_every = 64", "eval_every = 512"))
    out = tmp_path / "out"
    command = [sys.executable, str(ROOT / "scripts" / "sweep.py"), str(config), "--out", str(out), "--workers", "1"]
    driver = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
    run_dir = out / "runs" / "att" / "n3" / "seed0"
    deadline = time.time() + 300
    while not (run_dir / "checkpoint.zip").is_file():
        assert driver.poll() is None and time.time() < deadline, "no checkpoint appeared"
        time.sleep(0.2)
    started = reaper.descendants(driver.pid)
    assert len(started) >= 3  # the cluster's head processes, its agents and the trial's worker
    driver.kill()
    driver.wait(timeout=60)
    deadline = time.time() + 30
    while [p for p, s in started if reaper.start_time(p) == s] and time.time() < deadline:
        time.sleep(0.5)
    left = [p for p, s in started if reaper.start_time(p) == s]
    assert left == [], [command_line(p) for p in left]
    res = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, env=ENV, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    attempts = [json.loads(line) for line in (run_dir / "attempts.jsonl").read_text().splitlines()]
    assert attempts[-1]["from_steps"] > 0
    assert json.loads((run_dir / "manifest.json").read_text())["steps"] == 8192


def command_line(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()[:200]
    except OSError:
        return "?"


@pytest.mark.slow
def test_sigterm_of_an_evaluation_leaves_the_old_output_and_no_staging_folder(tmp_path, checkpoints, episodes):
    out = tmp_path / "eval"
    flags = ["--models", "ppo-att", "ppo-mlp", "--checkpoints", str(checkpoints), "--landmarks", "3", "--out", str(out)]
    command = [sys.executable, str(ROOT / "scripts" / "evaluate.py"), "--episodes", str(episodes), *flags]
    assert subprocess.run(command, cwd=ROOT, capture_output=True, env=ENV, timeout=300).returncode == 0
    before = (out / "results.json").read_bytes()
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    while not list(tmp_path.glob(".tmp-eval.*")):  # the staging folder: the run has started writing
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.005)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and err.count("\n") == 1 and "SIGTERM" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval"]
    assert (out / "results.json").read_bytes() == before
