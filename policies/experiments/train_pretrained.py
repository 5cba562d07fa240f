"""Train and export the committed pretrained policies (resumable; skips finished ones).

The families are the sweep file ``scripts/sweeps/pretrained.toml``: each of its trials
is trained by the training library (:func:`policies.training.train`, what
``scripts/train.py`` runs; docs/METHOD.md §5) into ``runs/<family>/n<N>/seed<S>``, and
its best model is exported, without optimizer state, with its training state and
manifest to ``policies/pretrained/<family>/n<N>/seed<S>/``. Rerunning resumes an
interrupted training, completes a finished one that was killed before its manifest,
and exports what is not exported yet. The trainings run one after the other in this
process; with ``--workers N`` or ``--address`` on Ray Tune (the installed runner, as in
:mod:`policies.experiments.sweep`).

Usage:
    python scripts/train_pretrained.py --groups ppo-att ppo-mlp [--landmarks 3 5 8] [--seeds 0 10 100]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from policies.checkpoints import checkpoint_path
from policies.episodes import PRETRAINED_DIR
from policies.experiments import cli
from policies.experiments.sweep import TrialRunner, TrialsFailed, run_serially
from policies.run_folder import export_run
from policies.settings import PPOSettings
from policies.sweeps import SWEEPS_DIR, Sweep, SweepError, Trial, load_sweep
from policies.tasks.exploration import EXPLORATION_TASK
from policies.training import TrainingInterrupted

SWEEP_FILE = SWEEPS_DIR / "pretrained.toml"
"""The committed families (shipped with the package as well)."""


def destination(trial: Trial, dest: Path) -> Path:
    """Where a trial's exported ``model.zip`` goes: ``dest/<family>/n<counts>/seed<S>/model.zip``.

    A joint exploration family has no count folder, ``dest/<family>/seed<S>/model.zip``,
    where ``scripts/exploration_eval.py`` looks for ``ppo-joint-rho<RHO>``.
    """
    if trial.task_kind is EXPLORATION_TASK:
        return dest / trial.family / f"seed{trial.seed}" / "model.zip"
    return checkpoint_path(trial.family, "-".join(map(str, trial.landmarks)), trial.seed, dest)


def build_parser(families: list[str]) -> argparse.ArgumentParser:
    """The command's flags (``--groups`` choices: the sweep file's families)."""
    p = cli.Parser(
        prog="train_pretrained.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--sweep", type=Path, default=SWEEP_FILE, help="sweep file of the families")
    p.add_argument("--groups", nargs="+", choices=families or None, default=["ppo-att", "ppo-mlp"])
    p.add_argument(
        "--landmarks", type=cli.positive_int, nargs="+", default=None, help="only these counts (mixed runs: all)"
    )
    p.add_argument("--seeds", type=cli.non_negative_int, nargs="+", default=None, help="only these seeds")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="where the training runs go (default runs)")
    p.add_argument(
        "--dest", type=Path, default=PRETRAINED_DIR, help="where the exported models go (default policies/pretrained)"
    )
    p.add_argument("--steps", type=cli.positive_int, default=None, help="environment steps per model (default: file)")
    p.add_argument(
        "--torch-threads",
        type=cli.non_negative_int,
        default=None,
        help=f"torch threads per training (default: the file's; the settings' default {PPOSettings().torch_threads})",
    )
    return p


def selected(sweep: Sweep, args: argparse.Namespace) -> list[Trial]:
    """The trials of the chosen families, counts and seeds, with the flags' steps and threads."""
    trials = []
    for t in sweep.trials:
        if t.family not in args.groups or (args.seeds is not None and t.seed not in args.seeds):
            continue
        if args.landmarks is not None and len(t.landmarks) == 1 and t.landmarks[0] not in args.landmarks:
            continue
        if args.steps is not None:
            t = replace(t, steps=args.steps)
        if args.torch_threads is not None:
            t = replace(t, ppo={**t.ppo, "torch_threads": args.torch_threads})
        trials.append(t)
    return trials


def main(argv: list[str] | None = None, runner: TrialRunner | None = None) -> int:
    """Train and export the chosen pretrained families; returns the exit code (2 for bad input).

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).
        runner: Where the trainings run when its flags are given (default: the installed runner,
            :func:`cli.installed_backend` of :data:`cli.TRIAL_RUNNERS`); otherwise one after the other
            in this process.

    """
    given = list(sys.argv[1:] if argv is None else argv)
    try:
        runner = cli.backend_or_installed(runner, cli.TRIAL_RUNNERS)
        pre = argparse.ArgumentParser(add_help=False)
        pre.add_argument("--sweep", type=Path, default=SWEEP_FILE)
        sweep = load_sweep(pre.parse_known_args(given)[0].sweep)
        families = list(dict.fromkeys(t.family for t in sweep.trials))
        args = cli.parse_args(build_parser(families), given, runner)
        trials = selected(sweep, args)
        for trial in trials:
            trial.run(args.runs)  # the flags' steps and threads are in range
    except (SweepError, ValueError) as exc:
        return cli.fail(exc)
    todo = []
    for trial in trials:
        dest = destination(trial, args.dest)
        if dest.is_file() and dest.with_name("manifest.json").is_file():
            print(f"{dest} exists; skipping")
        else:
            todo.append(trial)
    try:
        if todo:
            runs = args.runs.absolute()
            if not cli.flags_given(runner, args):
                run_serially(sweep, todo, runs)
            else:
                runner.run(replace(sweep, trials=tuple(todo)), todo, runs, runs / "sweeps" / sweep.name, args)
        for trial in todo:
            dest = destination(trial, args.dest)
            export_run(args.runs / trial.name, dest)
            print(f"exported {dest}")
    except TrainingInterrupted as exc:
        print(f"stopped at step {exc.steps} (checkpointed); rerun the same command to resume", file=sys.stderr)
        return 128 + exc.signum
    except (TrialsFailed, cli.BackendError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, cli.BackendError) else 1
    except ValueError as exc:
        return cli.fail(exc)
    return 0
