"""Time to quality: how long PPO training takes until its validation reward first reaches a target.

The target is the paper's PPO-att reward at 5 landmarks (Table I, 30.27 nats;
:data:`PAPER_REWARD`). :func:`measure` trains one model with the project's training
loop (:func:`policies.training.train`, docs/METHOD.md §5) in a temporary run folder,
validating every ``settings.eval_every`` steps on the usual validation episodes
(layout seed 7, never the test episodes), and records after each validation, through
the loop's ``on_validation`` hook:

* ``train_s``: wall seconds since the training started, validations excluded (model
  and environment construction and the loop's checkpoints included);
* ``train_cpu_s``: the process's CPU seconds (all torch threads) over the same span;
* ``wall_s``: wall seconds with the validations.

The time to quality is ``train_s`` at the first validation whose reward is at or above
the target (:func:`first_crossing`); with ``stop_at_target`` the run ends there, else
it trains to its step cap and its final validation gives the final reward. A run that
never gets there reports ``None``.

:func:`run_sweep` runs the trials of a sweep file (:mod:`policies.sweeps`) one after
the other through :func:`measure` (``scripts/time_to_quality.py``); ``scripts/benchmark.py``
reports the default settings' figure as ``time_to_paper_reward_s``.

Usage:
    python scripts/time_to_quality.py scripts/sweeps/time_to_quality.toml --out outputs/ttq
    python scripts/time_to_quality.py scripts/sweeps/time_to_quality.toml --families committed b256-e3-lr3-decay --full
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from policies.experiments import cli
from policies.experiments.sweep import select
from policies.reporting import PAPER_TABLE
from policies.run import TrainRun
from policies.settings import PPOSettings
from policies.sweeps import Sweep, SweepError, Trial, load_sweep
from policies.tasks.landmark import LandmarkOptions, training_task
from policies.training import train
from sim.config import TaskConfig, check_finite, check_positive_int
from sim.io import atomic_write_json, atomic_write_text, ensure_writable_dir, read_json_file
from sim.markdown import Column, markdown_table

PAPER_REWARD = PAPER_TABLE[("ppo-att", False)][5][0]
"""The paper's PPO-att reward at 5 landmarks without motion noise (Table I), nats."""


@dataclass(frozen=True)
class QualityTarget:
    """What a time-to-quality run aims at and how long it may try.

    Attributes:
        reward: Validation reward to reach, nats (mean over the validation episodes).
        max_steps: Step cap, environment steps: a run that has not reached
            ``reward`` by then reports no time.
        stop_at_target: End the run at the first validation that reaches
            ``reward``; False trains to ``max_steps`` for the final reward.

    """

    reward: float = PAPER_REWARD
    max_steps: int = 1_000_000
    stop_at_target: bool = True

    def __post_init__(self) -> None:
        check_finite("reward", self.reward)
        check_positive_int("max_steps", self.max_steps)


@dataclass(frozen=True)
class Validation:
    """One validation of a time-to-quality run.

    Attributes:
        steps: Environment steps trained when it ran.
        reward: Mean validation reward, nats.
        train_s: Wall seconds of training so far, validations excluded.
        train_cpu_s: Process CPU seconds of training so far, validations excluded.
        wall_s: Wall seconds so far, validations included.

    """

    steps: int
    reward: float
    train_s: float
    train_cpu_s: float
    wall_s: float


def first_crossing(history: Sequence[Validation], reward: float) -> Validation | None:
    """The first validation of ``history`` (in training order) whose reward is at least ``reward``, or None."""
    return next((v for v in history if v.reward >= reward), None)


class _TargetReached(Exception):
    """Raised by the validation hook to end a run at the crossing."""


class _Recorder:
    """The ``on_validation`` hook of :func:`measure`: times each validation, stops at the target."""

    def __init__(self, target: QualityTarget) -> None:
        self.target = target
        self.history: list[Validation] = []
        self.validation_s = 0.0
        self.validation_cpu_s = 0.0
        self.wall0 = time.perf_counter()
        self.cpu0 = time.process_time()

    def __call__(self, steps: int, score: dict[str, Any]) -> None:
        wall, cpu = time.perf_counter() - self.wall0, time.process_time() - self.cpu0
        self.validation_s += score["validation_s"]
        self.validation_cpu_s += score["validation_cpu_s"]
        record = Validation(steps, score["reward_mean"], wall - self.validation_s, cpu - self.validation_cpu_s, wall)
        self.history.append(record)
        if self.target.stop_at_target and record.reward >= self.target.reward:
            raise _TargetReached


def uptime() -> str:
    """The ``uptime`` line (load averages), or "" where it cannot run."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def measure(
    settings: PPOSettings,
    target: QualityTarget = QualityTarget(),
    model: str = "ppo-att",
    task: TaskConfig | None = None,
    seed: int = 0,
    workdir: str | Path | None = None,
) -> dict[str, Any]:
    """Train ``model`` with ``settings`` until its validation reward reaches ``target`` (or its step cap).

    Args:
        settings: PPO settings; their ``eval_every`` sets how finely the crossing is
            resolved and ``eval_episodes`` the validation episodes.
        target: The reward to reach, the step cap, whether to stop at the crossing.
        model: ``"ppo-att"`` or ``"ppo-mlp"``.
        task: Training task (default: the 5-landmark preset, the paper's figure's).
        seed: Training seed.
        workdir: Where the temporary run folder goes (default: the system's).

    Returns:
        ``reached``, ``time_to_target_s`` / ``_cpu_s`` / ``_wall_s`` and ``steps_to_target``
        (None when not reached), ``trained_steps``, ``final_reward`` (the last
        validation's; the final step's when the run was not stopped), ``best_reward``,
        ``validation_s``, ``curve`` (``[steps, reward, train_s]`` per validation),
        the target, model, seed, landmark count, ``settings`` and the load before and after.

    """
    task = task or TaskConfig.preset(5)
    recorder = _Recorder(target)
    load_before, uptime_before = os.getloadavg(), uptime()
    with tempfile.TemporaryDirectory(prefix="ttq-", dir=workdir) as tmp:
        run = TrainRun(Path(tmp) / "run", LandmarkOptions(model, task), seed, target.max_steps, settings)
        recorder.wall0, recorder.cpu0 = time.perf_counter(), time.process_time()
        try:
            train(run, resume=False, progress_bar=False, log_tensorboard=False, on_validation=recorder)
        except _TargetReached:
            pass
    history = recorder.history
    crossing = first_crossing(history, target.reward)
    return {
        "reached": crossing is not None,
        "time_to_target_s": None if crossing is None else crossing.train_s,
        "time_to_target_cpu_s": None if crossing is None else crossing.train_cpu_s,
        "time_to_target_wall_s": None if crossing is None else crossing.wall_s,
        "steps_to_target": None if crossing is None else crossing.steps,
        "trained_steps": history[-1].steps if history else 0,
        "final_reward": history[-1].reward if history else None,
        "best_reward": max(v.reward for v in history) if history else None,
        "validation_s": recorder.validation_s,
        "curve": [[v.steps, round(v.reward, 4), round(v.train_s, 2)] for v in history],
        "target_reward": target.reward,
        "max_steps": target.max_steps,
        "stopped_at_target": target.stop_at_target,
        "model": model,
        "seed": seed,
        "n_landmarks": task.n_landmarks,
        "settings": asdict(settings),
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "uptime_before": uptime_before,
        "uptime_after": uptime(),
    }


def summary(result: dict[str, Any]) -> str:
    """One line of a :func:`measure` result."""
    load = f"load {result['load_average_before'][0]:.2f} -> {result['load_average_after'][0]:.2f}"
    if not result["reached"]:
        return (
            f"never reached {result['target_reward']:.2f} within {result['trained_steps']} steps "
            f"(best {result['best_reward']:.2f}; {load})"
        )
    text = (
        f"reached {result['target_reward']:.2f} at step {result['steps_to_target']} after "
        f"{result['time_to_target_s']:.1f} s of training ({result['time_to_target_cpu_s']:.1f} CPU-s, "
        f"{result['time_to_target_wall_s']:.1f} s with validation)"
    )
    if not result["stopped_at_target"]:
        text += f"; final reward {result['final_reward']:.2f} at step {result['trained_steps']}"
    return f"{text}; {load}"


def warm_up() -> None:
    """Train one tiny rollout, so that the first measured run does not pay the process's one-time costs.

    The first training of a process spends a second or two on lazy imports and torch's
    first calls; measured runs that follow one another should not differ by that.
    """
    tiny = PPOSettings(n_envs=4, n_steps=16, batch_size=64, n_epochs=1, eval_every=64, eval_episodes=2)
    measure(replace(tiny, torch_threads=1), QualityTarget(reward=-1e9, max_steps=64))


# -- a sweep of settings, one trial at a time ---------------------------------------------------
def trial_target(sweep: Sweep, trial: Trial, full: bool) -> QualityTarget:
    """The target of ``trial``: the sweep's ``target_reward`` (default :data:`PAPER_REWARD`), its steps as the cap."""
    reward = PAPER_REWARD if sweep.target_reward is None else sweep.target_reward
    return QualityTarget(reward=reward, max_steps=trial.steps, stop_at_target=not full)


def measure_trial(sweep: Sweep, trial: Trial, full: bool = False, workdir: str | Path | None = None) -> dict:
    """:func:`measure` for one trial of a sweep (one landmark count), with the trial's name and settings.

    Raises:
        ValueError: For a mixed-count trial (the target is one count's reward).

    """
    if len(trial.landmarks) != 1:
        raise ValueError(f"trial {trial.name}: time to quality needs one landmark count, got {trial.landmarks}")
    result = measure(
        trial.settings(),
        trial_target(sweep, trial, full),
        trial.model,
        training_task(trial.landmarks, **trial.task),
        trial.seed,
        workdir,
    )
    return {"trial": trial.name, "family": trial.family, "ppo": trial.ppo, **result}


def results_markdown(sweep: Sweep, rows: Sequence[dict[str, Any]]) -> str:
    """The sweep's table: settings -> steps, training time, CPU time to the target, final reward.

    The settings column shows the PPO settings that differ between the rows; the final
    reward is that of a run trained to its step cap (``--full``), "stopped" otherwise.
    """
    keys = list(dict.fromkeys(k for r in rows for k in r["ppo"]))
    varying = [k for k in keys if len({repr(r["ppo"].get(k)) for r in rows}) > 1]

    def settings(r: dict[str, Any]) -> str:
        return ", ".join(f"{k}={r['ppo'][k]}" for k in varying if k in r["ppo"]) or "—"

    def final(r: dict[str, Any]) -> str:
        return "stopped" if r["stopped_at_target"] else f"{r['final_reward']:.2f} ({r['trained_steps']})"

    def load(r: dict[str, Any]) -> str:
        return f"{r['load_average_before'][0]:.2f} → {r['load_average_after'][0]:.2f}"

    columns = [
        Column("trial", "trial"),
        Column("settings", settings),
        Column("steps to target", "steps_to_target", "d"),
        Column("training s", "time_to_target_s", ".1f"),
        Column("CPU s", "time_to_target_cpu_s", ".1f"),
        Column("s with validation", "time_to_target_wall_s", ".1f"),
        Column("final reward (at step)", final),
        Column("load before → after", load),
    ]
    title = f"# Time to quality: sweep {sweep.name} (target {rows[0]['target_reward'] if rows else '—'})\n\n"
    return title + markdown_table(columns, rows)


def run_sweep(sweep: Sweep, out: Path, full: bool = False) -> list[dict[str, Any]]:
    """Measure every trial of ``sweep`` one after the other, writing ``out/results.json`` and ``results.md``.

    The files are rewritten after each trial; a rerun skips the trials they already
    hold with the same mode (``full`` or not), so a killed sweep continues.
    """
    out.mkdir(parents=True, exist_ok=True)
    warm_up()
    results_path = out / "results.json"
    done = read_json_file(results_path, "results")["rows"] if results_path.is_file() else []
    rows = {(r["trial"], not r["stopped_at_target"]): r for r in done}
    for k, trial in enumerate(sweep.trials, 1):
        if (trial.name, full) in rows:
            print(f"[{k}/{len(sweep.trials)}] {trial.name}: done before", flush=True)
            continue
        print(f"[{k}/{len(sweep.trials)}] {trial.name}", flush=True)
        result = measure_trial(sweep, trial, full)
        print(f"  {summary(result)}", flush=True)
        rows[(trial.name, full)] = result
        ordered = list(rows.values())
        atomic_write_json(results_path, {"sweep": sweep.name, "file": str(sweep.path), "rows": ordered})
        atomic_write_text(out / "results.md", results_markdown(sweep, ordered))
    return [rows[(t.name, full)] for t in sweep.trials]


def main(argv: list[str] | None = None) -> int:
    """The time-to-quality sweep command; returns the exit code (2: a bad flag or sweep file)."""
    p = cli.Parser(prog="time_to_quality.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config", type=Path, help="sweep file (TOML; see policies/sweeps.py)")
    p.add_argument("--out", type=Path, default=None, help="results folder (default outputs/ttq/<sweep name>)")
    p.add_argument("--families", nargs="+", default=None, help="only these families of the file")
    p.add_argument("--steps", type=cli.positive_int, default=None, help="step cap per trial instead of the file's")
    p.add_argument("--full", action="store_true", help="train each trial to its step cap for the final reward")
    try:
        args = p.parse_args(argv)
        sweep = load_sweep(args.config)
        trials = select(sweep, args).trials
        mixed = [t.name for t in trials if len(t.landmarks) != 1]
        if mixed:
            raise SweepError(f"{sweep.path}: {mixed[0]}: time to quality needs one landmark count per trial")
        out = args.out or Path("outputs") / "ttq" / sweep.name
        ensure_writable_dir(out)
    except ValueError as exc:
        return cli.fail(exc)
    run_sweep(replace(sweep, trials=trials), out, args.full)
    print(f"results in {out / 'results.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
