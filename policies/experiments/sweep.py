"""The sweep command: train every trial of a sweep file, resumably, and tabulate the results.

Each trial is one run of the training loop (:func:`policies.training.train`,
docs/METHOD.md §5) in ``RUNS/<trial name>`` (default ``RUNS`` = ``OUT/runs``), with
the checkpoints, best model and manifest of ``scripts/train.py``; a rerun of the same
command resumes every unfinished trial from its checkpoint and skips the complete ones.
The trials run one after the other in this process; with ``--workers N`` or ``--address``
the installed :class:`TrialRunner` runs them (Ray Tune's, ``active_perception_ray``, where the
project is installed). Writes to ``OUT``:

    results.json   the sweep, and a row per trial (status, steps, best and final validation, curve)
    results.md     the same as a table
    curves.png     validation reward over steps, a panel per family

A bad sweep file (unknown key, wrong type, empty grid, value out of range) is one line
on stderr and exit 2 before any trial starts. Exit 1 if a trial failed (the others
run on; the results show which).

``OUT`` is the sweep's own folder: it is marked (:data:`SWEEP_MARKER`) when first used,
and a folder that holds other files is refused (exit 2) rather than written into. One
sweep writes it at a time (its lock file, :data:`sim.io.LOCK_FILE`): a second command
on the same ``OUT`` exits 2 at once naming the first one's pid, and each trial holds
its run folder's lock while it trains.

Examples:
    python scripts/sweep.py scripts/sweeps/example.toml
    python scripts/sweep.py scripts/sweeps/pretrained.toml --runs runs --families ppo-att ppo-mlp --workers 2

"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

from policies.experiments import cli
from policies.run import RunMismatch
from policies.sweeps import (
    Sweep,
    SweepError,
    Trial,
    load_sweep,
    results_markdown,
    results_rows,
    save_curves,
    trial_state,
)
from policies.training import TrainingInterrupted, train
from sim.io import LOCK_FILE, atomic_write_json, atomic_write_text, ensure_writable_dir, folder_lock, read_json_file


class TrialsFailed(RuntimeError):
    """Some trials ended with an error; the message lists them (one line)."""


class TrialRunner(Protocol):
    """Where a sweep's trials run: its flags, and a call that runs trials to their end.

    Attributes:
        flags: The runner's flags (each taking one value).

    """

    flags: tuple[str, ...]

    def add_flags(self, parser: argparse.ArgumentParser) -> None:
        """Add the runner's flags to the command's parser."""

    def run(self, sweep: Sweep, trials: Sequence[Trial], runs: Path, out: Path, args: argparse.Namespace) -> None:
        """Train ``trials`` in ``runs`` (resuming each from its checkpoint), keeping any state under ``out``.

        Raises:
            TrialsFailed: If some trials failed after their retries.
            cli.BackendError: If the runner cannot start.

        """


SWEEP_MARKER = ".active-perception-sweep"
"""File in every sweep folder: only such a folder (or an empty one) is written into by a sweep,
so ``--out`` pointed at a folder of other files never mixes the sweep's files with them."""

ATTEMPTS_FILE = "attempts.jsonl"
"""In a trial's run folder: a line per start of its training (process id, step it started from, time)."""


def experiment_name(trials: Sequence[Trial]) -> str:
    """The scheduler's experiment folder of a set of trials: a restart of the same command finds (and restores) it."""
    import hashlib

    key = "\n".join(f"{t.name} {t.steps}" for t in trials)
    return "tune-" + hashlib.sha256(key.encode()).hexdigest()[:10]


def train_trial(trial: Trial, runs: Path, on_validation: Any = None) -> dict[str, Any]:
    """Train one trial in ``runs / trial.name``: resume it, complete it, or start it; returns its manifest.

    Each start appends a line to the run folder's ``attempts.jsonl`` (which process
    trained it from which step), so a restart after a killed worker shows there.
    """
    run = trial.run(runs)
    run.out.mkdir(parents=True, exist_ok=True)
    # Held from the attempt's line on, so a trial refused for a busy folder writes nothing there.
    with folder_lock(run.out / LOCK_FILE, run.out, "run folder"):
        state = trial_state(trial, runs)
        attempt = {"pid": os.getpid(), "from_steps": state["steps"] if state else 0, "time": round(time.time(), 1)}
        with open(run.out / ATTEMPTS_FILE, "a", encoding="utf-8") as log:
            log.write(json.dumps(attempt) + "\n")
        return train(run, resume=True, progress_bar=False, log_tensorboard=True, on_validation=on_validation)


def is_sweep_folder(out: Path) -> bool:
    """Whether ``out`` may be a sweep's folder: new, empty, marked, or an unmarked one of an older version."""
    if not out.exists():
        return True
    if not out.is_dir():
        return False
    names = {p.name for p in out.iterdir()} - {LOCK_FILE}
    if not names or SWEEP_MARKER in names:
        return True
    # Sweep folders from before the marker: their results.json is a sweep's.
    try:
        document = read_json_file(out / "results.json", "results")
    except ValueError:
        return False
    return isinstance(document, dict) and {"sweep", "trials", "runs"} <= document.keys()


def check_sweep_folder(out: Path) -> None:
    """Refuse a ``--out`` that holds files no sweep wrote.

    Raises:
        ValueError: One line naming the folder.

    """
    if out.exists() and not out.is_dir():
        raise ValueError(f"sweep folder {out} is a file; give a folder path (--out)")
    if not is_sweep_folder(out):
        raise ValueError(
            f"sweep folder {out} already holds files that no sweep of this project wrote; "
            "give a new or empty folder, or an earlier sweep's folder (--out)"
        )


def run_serially(sweep: Sweep, trials: Sequence[Trial], runs: Path) -> None:
    """Train the trials one after the other in this process, printing each validation.

    Raises:
        TrialsFailed: Naming the trials whose settings clash with their checkpoints or that failed.

    """
    failed = []
    for k, trial in enumerate(trials, 1):
        print(f"[{k}/{len(trials)}] {trial.name}", flush=True)

        def show(steps: int, score: dict, name: str = trial.name) -> None:
            print(f"  {name} step {steps}: validation reward {score['reward_mean']:.2f}", flush=True)

        try:
            train_trial(trial, runs, show)
        except (RunMismatch, ValueError) as exc:
            failed.append(f"{trial.name} ({str(exc).splitlines()[0]})")
    if failed:
        raise TrialsFailed(f"{len(failed)} trial(s) failed: {'; '.join(failed)}")


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    p = cli.Parser(prog="sweep.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config", type=Path, help="sweep file (TOML; see policies/sweeps.py and scripts/sweeps/)")
    p.add_argument("--out", type=Path, default=None, help="sweep folder (default runs/sweeps/<name>)")
    p.add_argument("--runs", type=Path, default=None, help="root of the trials' run folders (default OUT/runs)")
    p.add_argument("--families", nargs="+", default=None, help="only these families of the file")
    p.add_argument("--steps", type=cli.positive_int, default=None, help="steps per trial instead of the file's")
    p.add_argument("--report-only", action="store_true", help="train nothing: tabulate what the run folders hold")
    return p


def select(sweep: Sweep, args: argparse.Namespace) -> Sweep:
    """The sweep with the command line's family filter and step budget applied.

    Raises:
        SweepError: For a family the file does not define.

    """
    trials = sweep.trials
    if args.families:
        known = list(dict.fromkeys(t.family for t in trials))
        unknown = [f for f in args.families if f not in known]
        if unknown:
            raise SweepError(f"{sweep.path}: no family {unknown[0]!r} (families: {', '.join(known)})")
        trials = tuple(t for t in trials if t.family in args.families)
    if args.steps is not None:
        trials = tuple(replace(t, steps=args.steps) for t in trials)
    return replace(sweep, trials=trials, steps=args.steps or sweep.steps)


def write_results(sweep: Sweep, runs: Path, out: Path) -> list[dict[str, Any]]:
    """Write ``results.json``, ``results.md`` and ``curves.png`` of the trials' run folders into ``out``."""
    rows = results_rows(sweep, runs)
    document = {
        "sweep": sweep.name,
        "file": str(sweep.path),
        "steps_per_trial": sweep.steps,
        "runs": str(runs),
        "complete": sum(r["status"] == "complete" for r in rows),
        "trials": rows,
    }
    atomic_write_json(out / "results.json", document)
    atomic_write_text(out / "results.md", results_markdown(sweep, rows))
    save_curves(out / "curves.png", sweep, rows)
    return rows


def main(argv: list[str] | None = None, runner: TrialRunner | None = None) -> int:
    """The command line: 0 when every trial is complete, 1 if some failed, 2 for a bad sweep file or flag.

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).
        runner: Where the trials run when its flags are given (default: the installed runner,
            :func:`cli.installed_backend` of :data:`cli.TRIAL_RUNNERS`); otherwise one after the other
            in this process.

    """
    return cli.handle_interrupts(lambda: _main(argv, runner))


def _main(argv: list[str] | None, runner: TrialRunner | None) -> int:
    started = time.perf_counter()
    try:
        runner = cli.backend_or_installed(runner, cli.TRIAL_RUNNERS)
        args = cli.parse_args(build_parser(), argv, runner)
        sweep = select(load_sweep(args.config), args)
        out = args.out or Path("runs") / "sweeps" / sweep.name
        runs = args.runs or out / "runs"
        check_sweep_folder(out)
        ensure_writable_dir(out)
    except ValueError as exc:
        return cli.fail(exc)
    out, runs = out.absolute(), runs.absolute()
    try:
        with folder_lock(out / LOCK_FILE, out, "sweep folder"):
            ensure_writable_dir(runs)
            (out / SWEEP_MARKER).touch()
            return run_sweep(sweep, runs, out, args, runner, started)
    except ValueError as exc:  # the folder in use (FolderBusy), or RUNS not writable
        return cli.fail(exc)


def run_sweep(
    sweep: Sweep, runs: Path, out: Path, args: argparse.Namespace, runner: TrialRunner | None, started: float
) -> int:
    """Train the sweep's trials (unless ``--report-only``) and write its results; returns the exit code."""
    print(f"sweep {sweep.name}: {len(sweep.trials)} trials of {sweep.steps} steps; run folders in {runs}", flush=True)
    code = 0
    try:
        if not args.report_only:
            if not cli.flags_given(runner, args):
                run_serially(sweep, sweep.trials, runs)
            else:
                runner.run(sweep, sweep.trials, runs, out, args)
    except TrialsFailed as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 1
    except cli.BackendError as exc:
        return cli.fail(exc)
    except TrainingInterrupted as exc:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        code = 128 + exc.signum
    except (KeyboardInterrupt, cli.Terminated) as exc:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        code = cli.TERMINATED_EXIT if isinstance(exc, cli.Terminated) else cli.INTERRUPTED_EXIT
    rows = write_results(sweep, runs, out)
    print(results_markdown(sweep, rows))
    done = sum(r["status"] == "complete" for r in rows)
    print(f"{done}/{len(rows)} trials complete; wrote {out}/results.json, results.md, curves.png "
          f"in {time.perf_counter() - started:.0f} s")  # fmt: skip
    return code
