"""Train a PPO-att or PPO-mlp policy on the 2-D landmark task, or the joint network on the exploration task.

Examples:
    python scripts/train.py --model ppo-att --landmarks 5 --seed 0
    python scripts/train.py --model ppo-mlp --landmarks 8 --steps 200000 --out runs/mlp8
    python scripts/train.py --task exploration --rho 0.2 --seed 0

``--task exploration`` trains the joint network (``ppo-joint``, docs/METHOD.md §8,
docs/EXPLORATION.md) on ``JointExploration2D-v0`` through the same loop; its run
folder defaults to runs/ppo-joint/rho<RHO>/seed<S>.

The run folder holds ``checkpoint.zip`` (latest model with its training state),
``model.zip`` (best on the validation episodes), ``manifest.json`` (written when
the run is complete) and TensorBoard logs under ``tb/``.

Rerunning the same command resumes from the last checkpoint with the step count
carried on, after Ctrl-C, SIGTERM (both checkpoint before stopping) or a killed
process; ``--steps`` may be raised to train further. Rerunning a complete run
completes whatever a kill left undone and exits 0. A resume with other settings
than the checkpoint's is refused (exit 2) naming the flags that differ; pass
``--fresh`` to start over (the folder's previous run files are removed first).
A folder that holds a finished model but no ``checkpoint.zip`` (e.g. a copy of
``policies/pretrained/<model>/n<N>/seed<S>``) has nothing to resume: it is refused
(exit 2) rather than trained over; pass ``--fresh`` to replace it.

One process trains in a run folder at a time: a second one on the same folder exits
2 at once naming the first one's pid (the lock file ``.active-perception-lock`` in the
folder; a killed run's lock is taken over).

"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

from policies.run import DEFAULT_STEPS, RunMismatch, TrainRun, make_run
from policies.settings import PPOSettings, add_settings_arguments, flag_name
from policies.tasks import TASKS
from policies.training import TrainingInterrupted, train
from sim.io import ensure_writable_dir

INTERRUPTED_EXIT = 130
"""Exit code of a run stopped by Ctrl-C outside the training loop (128 + SIGINT)."""

RUN_FLAGS = {"kind": "--task", "model": "--model", "seed": "--seed", "init_from": "--init-from"}
"""The flag of each identity key shared by the tasks (beside ``settings.<field>``, one flag per PPO setting)."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line: the task, its flags, the run folder, and one flag per PPO setting."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--task",
        choices=tuple(TASKS),
        default="landmark",
        help="landmark localization (default) or joint exploration (docs/METHOD.md §8)",
    )
    models = [m for task in TASKS.values() for m in task.models]
    defaults = ", ".join(f"{t.default_model} for {t.name}" for t in TASKS.values())
    p.add_argument("--model", choices=models, default=None, help=f"default: {defaults}")
    p.add_argument(
        "--landmarks",
        type=int,
        nargs="+",
        default=[5],
        help="number of landmarks (default 5); several (e.g. 3 5 8) train one PPO-att model on a mix",
    )
    for task in TASKS.values():
        task.add_arguments(p.add_argument_group(f"{task.name} task (--task {task.name})"))
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument(
        "--steps", type=int, default=DEFAULT_STEPS, help=f"environment steps to train for (default {DEFAULT_STEPS})"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run folder (default runs/<model>/n<N>/seed<S>; exploration: runs/ppo-joint/rho<RHO>/seed<S>)",
    )
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="MODEL",
        help="start from this trained model's weights (a model.zip of the same network, e.g. "
        "policies/pretrained/ppo-att-square/n5/seed0/model.zip) instead of fresh ones: fine-tuning",
    )
    p.add_argument(
        "--fresh", action="store_true", help="start over: remove the folder's previous run, checkpoint included"
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_settings_arguments(p.add_argument_group("PPO settings (defaults: the task's)"))
    return p.parse_args(argv)


def run_from_args(args: argparse.Namespace, command: str) -> TrainRun:
    """The run of the command line ``args`` (:func:`policies.run.make_run`).

    Raises:
        ValueError: For another task's flag or model, or a setting out of range.

    """
    names = {"model", "landmarks", *(k for task in TASKS.values() for k in task.option_names)}
    return make_run(
        args.task,
        {k: getattr(args, k) for k in names},
        seed=args.seed,
        steps=args.steps,
        settings={f.name: getattr(args, f.name, None) for f in fields(PPOSettings)},
        out=args.out,
        command=command,
        init_from=args.init_from,
    )


def mismatch_message(exc: RunMismatch) -> str:
    """One line naming the flags whose values differ from the checkpoint's run."""
    known = {**RUN_FLAGS, **{k: f for task in TASKS.values() for k, f in task.flags.items()}}
    flags: dict[str, tuple] = {}
    for key, saved, now in exc.differences:
        flag = flag_name(key.removeprefix("settings.")) if key.startswith("settings.") else known.get(key, key)
        flags.setdefault(flag, (saved, now))
    listed = ", ".join(f"{flag} (checkpoint {saved!r}, now {now!r})" for flag, (saved, now) in flags.items())
    return (
        f"{exc.checkpoint} was trained with other settings: {listed}; "
        "rerun with the checkpoint's values, or pass --fresh to start over"
    )


def summary(run: TrainRun, manifest: dict[str, Any]) -> str:
    """The closing line of a complete run."""
    final = manifest["final_validation"]
    what, extra = run.task.summary(run.options, final)
    return (
        f"complete: {run.model} {what} seed={run.seed}: {manifest['steps']} steps in "
        f"{manifest['wall_time_s']:.0f} s; best validation reward {manifest['best_validation']['reward_mean']:.2f}, "
        f"final {final['reward_mean']:.2f} ({extra}); model at {run.best_model}"
    )


def main(argv: list[str] | None = None) -> int:
    """Train (or resume, or complete) one run; returns the exit code (2 for bad input)."""
    args = parse_args(argv)
    command = shlex.join(["python", "scripts/train.py", *map(str, sys.argv[1:] if argv is None else argv)])
    try:
        run = run_from_args(args, command)
        ensure_writable_dir(run.out)
        manifest = train(run, resume=not args.fresh, progress_bar=not args.no_progress)
    except RunMismatch as exc:
        print(f"error: {mismatch_message(exc)}", file=sys.stderr)
        return 2
    except TrainingInterrupted as exc:
        print(f"stopped at step {exc.steps} (checkpointed); rerun the same command to resume", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        return INTERRUPTED_EXIT
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(summary(run, manifest))
    return 0
