"""Train a PPO-att or PPO-mlp policy on the 2-D landmark localization task.

Examples:
    python scripts/train.py --model ppo-att --landmarks 5 --seed 0
    python scripts/train.py --model ppo-mlp --landmarks 8 --steps 200000 --out runs/mlp8

The run folder holds ``checkpoint.zip`` (latest model with its training state),
``model.zip`` (best on the validation episodes), ``manifest.json`` (written when
the run is complete) and TensorBoard logs under ``tb/``.

Rerunning the same command resumes from the last checkpoint with the step count
carried on, after Ctrl-C, SIGTERM (both checkpoint before stopping) or a killed
process; ``--steps`` may be raised to train further. Rerunning a complete run
completes whatever a kill left undone and exits 0. A resume with other settings
than the checkpoint's is refused (exit 2) naming the flags that differ; pass
``--fresh`` to start over (the folder's previous run files are removed first).

"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from policies.networks import MODELS
from policies.settings import add_settings_arguments, flag_name, settings_from_args
from policies.training import DEFAULT_STEPS, RunMismatch, TrainingInterrupted, TrainRun, train, training_task
from sim.config import FOV_SHAPES, SensorConfig, TaskConfig
from sim.io import ensure_writable_dir

TASK_FLAGS = {
    "model": "--model",
    "seed": "--seed",
    "landmark_counts": "--landmarks",
    "task.n_landmarks": "--landmarks",
    "task.horizon": "--horizon",
    "task.bound": "--bound",
    "task.motion_noise": "--motion-noise",
    "task.high_info_prob": "--high-info-prob",
    "task.sensor.fov_shape": "--fov-shape",
    "task.sensor.fov_size": "--fov-size",
}
"""The flag of each run setting that is not a PPO setting (see :class:`policies.training.RunMismatch`)."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line: task flags, the run folder, and one flag per PPO setting."""
    task, sensor = TaskConfig(), SensorConfig()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", choices=MODELS, default="ppo-att")
    p.add_argument(
        "--landmarks",
        type=int,
        nargs="+",
        default=[5],
        help="number of landmarks (default 5); several (e.g. 3 5 8) train one PPO-att model on a mix",
    )
    p.add_argument(
        "--horizon", type=int, default=None, help="steps per episode (default: the preset, docs/METHOD.md §1–3)"
    )
    p.add_argument(
        "--bound",
        type=float,
        default=None,
        help="landmark area half-width, m (default: the preset, docs/METHOD.md §1–3)",
    )
    p.add_argument("--fov-shape", choices=FOV_SHAPES, default=None, help=f"field of view (default {sensor.fov_shape})")
    p.add_argument(
        "--fov-size", type=float, default=None, help=f"disc radius or square half-side, m (default {sensor.fov_size})"
    )
    p.add_argument(
        "--motion-noise",
        type=float,
        default=None,
        help=f"motion noise std per axis per step, m (default {task.motion_noise})",
    )
    p.add_argument(
        "--high-info-prob",
        type=float,
        default=None,
        help="beyond the paper: probability that an episode starts with one landmark at information "
        f"{task.high_info} (default {task.high_info_prob})",
    )
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument(
        "--steps", type=int, default=DEFAULT_STEPS, help=f"environment steps to train for (default {DEFAULT_STEPS})"
    )
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/<model>/n<N>/seed<S>)")
    p.add_argument(
        "--fresh", action="store_true", help="start over: remove the folder's previous run, checkpoint included"
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_settings_arguments(p.add_argument_group("PPO settings (defaults: the project's fast setup)"))
    return p.parse_args(argv)


def mismatch_message(exc: RunMismatch) -> str:
    """One line naming the flags whose values differ from the checkpoint's run."""
    flags: dict[str, tuple] = {}
    for key, saved, now in exc.differences:
        flag = flag_name(key.removeprefix("settings.")) if key.startswith("settings.") else TASK_FLAGS.get(key, key)
        flags.setdefault(flag, (saved, now))
    listed = ", ".join(f"{flag} (checkpoint {saved!r}, now {now!r})" for flag, (saved, now) in flags.items())
    return (
        f"{exc.checkpoint} was trained with other settings: {listed}; "
        "rerun with the checkpoint's values, or pass --fresh to start over"
    )


def main(argv: list[str] | None = None) -> int:
    """Train (or resume, or complete) one run; returns the exit code (2 for bad input)."""
    args = parse_args(argv)
    try:
        counts = tuple(sorted(set(args.landmarks)))
        task = training_task(
            counts,
            horizon=args.horizon,
            bound=args.bound,
            fov_shape=args.fov_shape,
            fov_size=args.fov_size,
            motion_noise=args.motion_noise,
            high_info_prob=args.high_info_prob,
        )
        settings = settings_from_args(args)
        label = "-".join(map(str, counts))
        out = args.out or Path("runs") / args.model / f"n{label}" / f"seed{args.seed}"
        command = shlex.join(["python", "scripts/train.py", *map(str, sys.argv[1:] if argv is None else argv)])
        run = TrainRun(
            out,
            args.model,
            task,
            args.seed,
            args.steps,
            settings,
            command,
            landmark_counts=counts if len(counts) > 1 else None,
        )
        ensure_writable_dir(out)
        manifest = train(run, resume=not args.fresh, progress_bar=not args.no_progress)
    except RunMismatch as exc:
        print(f"error: {mismatch_message(exc)}", file=sys.stderr)
        return 2
    except TrainingInterrupted as exc:
        print(f"stopped at step {exc.steps} (checkpointed); rerun the same command to resume", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        return 130
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    final = manifest["final_validation"]
    print(
        f"complete: {args.model} n={label} seed={args.seed}: {manifest['steps']} steps in "
        f"{manifest['wall_time_s']:.0f} s; best validation reward {manifest['best_validation']['reward_mean']:.2f}, "
        f"final {final['reward_mean']:.2f} (MAE {final['mae']:.3f}); model at {run.best_model}"
    )
    return 0
