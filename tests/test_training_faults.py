"""Fault injection: ``scripts/train.py`` killed (SIGKILL) at random moments always completes on rerun.

Kills land at seeded random moments: during the k-th file write (a temporary
is on disk), after a random time, or after the last periodic checkpoint (the
last rollout, the final evaluation and the final writes). After every kill the
checkpoint must load and agree with its state; every rerun that is not killed
must complete the run with the right step count, no temporaries and a manifest
that matches the model.
"""

import json
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO

from policies.run_folder import read_checkpoint_state, saved_steps
from policies.settings import PPOSettings
from sim.io import LOCK_FILE

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = PPOSettings(
    n_envs=4,
    n_steps=16,
    batch_size=64,
    n_epochs=1,
    eval_every=192,
    eval_episodes=4,
    checkpoint_every=64,
    torch_threads=1,
)
BUDGET = 640
"""Ten rollouts of 64 steps: nine periodic checkpoints, evaluations at 192, 384, 576 and the final 640."""
EVALUATIONS = [192, 384, 576, 640]
KILLS = 24
KILLS_PER_CHAIN = 4
MAX_CHAINS = 30
RUN_FILES = {"checkpoint.zip", "model.zip", "manifest.json", "tb"}


def command(out: Path, model: str) -> list[str]:
    flags = [sys.executable, str(ROOT / "scripts" / "train.py"), "--model", model, "--landmarks", "3"]
    flags += ["--steps", str(BUDGET), "--out", str(out), "--no-progress"]
    for name, value in asdict(SETTINGS).items():
        flags += ["--" + name.replace("_", "-"), str(value)]
    return flags


def temporaries(out: Path) -> set[str]:
    """Hidden files a write left (the run's lock file, held while it trains, is not one)."""
    names = {p.name for p in out.iterdir() if p.name.startswith(".")} if out.is_dir() else set()
    return names - {LOCK_FILE}


def checkpoint_steps(out: Path) -> int | None:
    try:
        return read_checkpoint_state(out / "checkpoint.zip")["steps"]
    except ValueError:
        return None


def run_and_kill(cmd: list[str], out: Path, plan: tuple[str, float, float] | None) -> str | None:
    """Run ``cmd`` and SIGKILL it as ``plan`` says (None: never).

    Returns:
        None if it was killed, else its standard output (it finished first, exit 0).

    """
    mode, a, b = plan or ("never", 0.0, 0.0)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = time.perf_counter()
    seen: set[str] = set()
    fire_at = None
    while proc.poll() is None and time.perf_counter() - started < 180:
        now = time.perf_counter()
        if fire_at is None:
            if mode == "time" and now - started >= a:
                fire_at = now
            elif mode == "write":
                seen |= temporaries(out)
                if len(seen) >= a:
                    fire_at = now + b
            elif mode == "end" and checkpoint_steps(out) == BUDGET - SETTINGS.rollout_steps:
                fire_at = now + a
        if fire_at is not None and now >= fire_at:
            proc.kill()
            proc.communicate(timeout=60)
            if proc.returncode == -9:
                return None
            break
        time.sleep(0.002)
    stdout, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    return stdout


def check_after_kill(out: Path) -> tuple[bool, int | None]:
    """Whatever a kill leaves: a checkpoint that loads and agrees with its state; a manifest only if complete.

    Returns:
        Whether a write was cut short (a temporary is left) and the checkpoint's step count.

    """
    steps = None
    if (out / "checkpoint.zip").is_file():
        state = read_checkpoint_state(out / "checkpoint.zip")
        assert state["steps"] == saved_steps(out / "checkpoint.zip")
        assert state["steps"] % SETTINGS.rollout_steps == 0
        PPO.load(out / "checkpoint.zip", device="cpu")
        steps = state["steps"]
    if (out / "manifest.json").is_file():
        check_complete(out, killed=True)
    return bool(temporaries(out)), steps


def check_complete(out: Path, model: str | None = None, killed: bool = False) -> None:
    names = {p.name for p in out.iterdir()}
    # A killed run may leave its lock file (the next run takes it over); a finished one removes it.
    allowed = RUN_FILES | {LOCK_FILE} if killed else RUN_FILES
    assert names <= allowed, names - allowed  # no temporaries of any name
    manifest = json.loads((out / "manifest.json").read_text())
    state = read_checkpoint_state(out / "checkpoint.zip")
    assert manifest["steps"] == state["steps"] == saved_steps(out / "checkpoint.zip") == BUDGET
    assert manifest["settings"] == state["run"]["settings"] == asdict(SETTINGS)
    assert manifest["model"] == state["run"]["model"] and (model is None or manifest["model"] == model)
    assert [e["steps"] for e in state["evaluations"]] == EVALUATIONS
    assert manifest["final_validation"] == state["evaluations"][-1]
    best = max(state["evaluations"], key=lambda e: e["reward_mean"])
    assert manifest["best_validation"] == {"steps": best["steps"], "reward_mean": best["reward_mean"]}
    assert saved_steps(out / "model.zip") == best["steps"]
    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == best["steps"]
    PPO.load(out / "checkpoint.zip", device="cpu")


@pytest.mark.slow
def test_kills_at_random_moments_never_break_a_run(tmp_path):
    t0 = time.perf_counter()
    calibration = tmp_path / "calibration"
    done = subprocess.run(command(calibration, "ppo-att"), cwd=ROOT, capture_output=True, text=True, timeout=300)
    duration = time.perf_counter() - t0
    assert done.returncode == 0, done.stderr
    check_complete(calibration, "ppo-att")

    rng = np.random.default_rng(20230529)
    kills, modes, chain, mid_write, late = 0, [], 0, 0, 0
    while kills < KILLS and chain < MAX_CHAINS:
        out = tmp_path / f"run{chain}"
        model = ("ppo-att", "ppo-mlp")[chain % 2]
        cmd = command(out, model)
        for attempt in range(KILLS_PER_CHAIN + 1):
            plan = None
            if attempt < KILLS_PER_CHAIN:
                mode = str(rng.choice(["write", "write", "time", "end"]))
                if mode == "write":  # the k-th temporary seen, then a delay inside or just after that write
                    plan = (mode, int(rng.integers(1, 7)), float(rng.uniform(0.0, 0.02)))
                elif mode == "time":
                    plan = (mode, float(rng.uniform(0.05, 0.6) * duration), 0.0)
                else:  # the last rollout, the final evaluation and writes
                    plan = (mode, float(rng.uniform(0.0, 0.6)), 0.0)
            stdout = run_and_kill(cmd, out, plan)
            if stdout is None:
                kills += 1
                modes.append(plan[0])
                cut, steps = check_after_kill(out)
                mid_write += cut
                late += steps is not None and steps >= BUDGET - SETTINGS.rollout_steps
                continue
            assert "complete:" in stdout  # this rerun was not killed: it completed the run
            check_complete(out, model)
            break
        chain += 1

    # A complete run's rerun is a no-op that exits 0.
    again = subprocess.run(command(calibration, "ppo-att"), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "complete:" in again.stdout, again.stderr
    check_complete(calibration, "ppo-att")
    print(
        f"{kills} kills in {chain} runs ({', '.join(f'{m}: {modes.count(m)}' for m in sorted(set(modes)))}; "
        f"{mid_write} during a write, {late} in the last rollout or after it) in {time.perf_counter() - t0:.0f} s"
    )
    assert kills >= KILLS and mid_write >= 1 and late >= 1, (kills, modes, mid_write, late)
