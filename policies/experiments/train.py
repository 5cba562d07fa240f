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
from pathlib import Path
from typing import Any

from policies.exploration_training import EXPLORATION_SETTINGS, MODEL
from policies.joint_network import JointNetworkSettings
from policies.networks import MODELS
from policies.settings import add_settings_arguments, flag_name, settings_from_args
from policies.training import (
    ADVANTAGE_NORMS,
    DEFAULT_STEPS,
    RunMismatch,
    TrainingInterrupted,
    TrainRun,
    train,
    training_task,
)
from sim.config import FOV_SHAPES, SensorConfig, TaskConfig
from sim.exploration_env import ExplorationConfig, make_config
from sim.io import ensure_writable_dir
from sim.sensor_model import SENSOR_MODELS, load_calibration
from sim.vec_env import COUNT_SAMPLINGS

INTERRUPTED_EXIT = 130
"""Exit code of a run stopped by Ctrl-C outside the training loop (128 + SIGINT)."""

TASK_FLAGS = {
    "model": "--model",
    "seed": "--seed",
    "landmark_counts": "--landmarks",
    "count_sampling": "--count-sampling",
    "advantage_norm": "--advantage-norm",
    "count_input": "--count-input",
    "sensor_model": "--sensor-model",
    "task.n_landmarks": "--landmarks",
    "task.horizon": "--horizon",
    "task.bound": "--bound",
    "task.motion_noise": "--motion-noise",
    "task.high_info_prob": "--high-info-prob",
    "task.sensor.fov_shape": "--fov-shape",
    "task.sensor.fov_size": "--fov-size",
    "kind": "--task",
    "task.rho": "--rho",
    "task.map.tile": "--tile",
    "task.cluster_prob": "--cluster-prob",
    "task.cluster_size": "--cluster-size",
    "task.time_input": "--time-input",
    "network.channels": "--conv-channels",
    "network.pool": "--map-pool",
    "network.share_features_extractor": "--separate-extractors",
    "network.centre_on_agent": "--centre-on-agent",
}
"""The flag of each run setting that is not a PPO setting (see :class:`policies.training.RunMismatch`)."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line: task flags, the run folder, and one flag per PPO setting."""
    task, sensor = TaskConfig(), SensorConfig()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--task",
        choices=("landmark", "exploration"),
        default="landmark",
        help="landmark localization (default) or joint exploration (docs/METHOD.md §8)",
    )
    p.add_argument("--model", choices=(*MODELS, MODEL), default=None, help=f"default ppo-att ({MODEL} for exploration)")
    p.add_argument(
        "--landmarks",
        type=int,
        nargs="+",
        default=[5],
        help="number of landmarks (default 5); several (e.g. 3 5 8) train one PPO-att model on a mix",
    )
    p.add_argument(
        "--sensor-model",
        choices=SENSOR_MODELS,
        default=None,
        help="the sensor: 'paper' (default, the paper's analytic sensor) or the calibrated 2-D twin of a MuJoCo "
        "preset (its detection rule, V and own-pose error; the FoV defaults to the camera footprint, a square "
        "of half-side 2 m; docs/METHOD.md §7)",
    )
    p.add_argument(
        "--count-sampling",
        choices=COUNT_SAMPLINGS,
        default=None,
        help="with several --landmarks: draw each episode's count uniformly ('episode', the default) or "
        "with probability ∝ 1/horizon, the same share of steps per count ('step'; docs/METHOD.md §5)",
    )
    p.add_argument(
        "--advantage-norm",
        choices=ADVANTAGE_NORMS,
        default=None,
        help="with several --landmarks: normalize advantages per minibatch only ('batch', the default) or "
        "first within each landmark count of a rollout ('count'; docs/METHOD.md §5)",
    )
    p.add_argument(
        "--count-input",
        action="store_const",
        const=True,
        default=None,
        help="with several --landmarks: the attention networks also read the landmark count (docs/METHOD.md §5)",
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
    joint, net = ExplorationConfig(), JointNetworkSettings()
    g = p.add_argument_group("exploration task (--task exploration)")
    g.add_argument(
        "--rho", type=float, default=None, help=f"weight ρ in [0, 1] of the landmark term (default {joint.rho})"
    )
    g.add_argument("--tile", type=float, default=None, help=f"tile side, m (default {joint.map.tile})")
    g.add_argument(
        "--cluster-prob",
        type=float,
        default=None,
        help="probability that a training episode's landmarks are clustered in one square of side "
        f"--cluster-size (default {joint.cluster_prob}: the paper's uniform draw; docs/EXPLORATION.md)",
    )
    g.add_argument(
        "--cluster-size", type=float, default=None, help=f"side of that square, m (default {joint.cluster_size})"
    )
    g.add_argument(
        "--time-input",
        action="store_true",
        help="the observation also carries the share of the episode left (key 'time'; docs/EXPLORATION.md)",
    )
    g.add_argument(
        "--conv-channels",
        type=int,
        nargs=2,
        default=None,
        help=f"channels of the map convolutions (default {net.channels})",
    )
    g.add_argument("--map-pool", type=int, default=None, help=f"average pooling of the map first (default {net.pool})")
    g.add_argument(
        "--separate-extractors", action="store_true", help="one features extractor each for actor and critic"
    )
    g.add_argument("--centre-on-agent", action="store_true", help="shift the map so the agent's tile is at its centre")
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


LANDMARK_ONLY = (
    "sensor_model",
    "count_sampling",
    "advantage_norm",
    "count_input",
    "horizon",
    "bound",
    "fov_shape",
    "fov_size",
    "motion_noise",
    "high_info_prob",
)
"""Flags of the landmark task's presets that the exploration task does not take."""

EXPLORATION_ONLY = ("rho", "tile", "cluster_prob", "cluster_size", "conv_channels", "map_pool")
"""Flags of the exploration task only."""


def exploration_run(args: argparse.Namespace, command: str) -> TrainRun:
    """The exploration run of the command line ``args``.

    Raises:
        ValueError: For a landmark-task flag, or a setting out of range (ρ outside
            [0, 1], a tile of size 0, ...).

    """
    given = [flag_name(k) for k in LANDMARK_ONLY if getattr(args, k) is not None]
    if len(args.landmarks) > 1:
        given.append("--landmarks (several)")
    if given:
        raise ValueError(f"{', '.join(given)} are for the landmark task only (not --task exploration)")
    joint_default = ExplorationConfig()
    config = make_config(
        rho=0.2 if args.rho is None else args.rho,
        tile=1.0 if args.tile is None else args.tile,
        n_landmarks=args.landmarks[0],
        cluster_prob=joint_default.cluster_prob if args.cluster_prob is None else args.cluster_prob,
        cluster_size=joint_default.cluster_size if args.cluster_size is None else args.cluster_size,
        time_input=args.time_input,
    )
    base = JointNetworkSettings()
    network = JointNetworkSettings(
        channels=tuple(args.conv_channels) if args.conv_channels else base.channels,
        kernels=base.kernels,
        pool=base.pool if args.map_pool is None else args.map_pool,
        hidden=base.hidden,
        share_features_extractor=not args.separate_extractors,
        centre_on_agent=args.centre_on_agent,
    )
    settings = settings_from_args(args, EXPLORATION_SETTINGS)
    out = args.out or Path("runs") / MODEL / f"rho{config.rho:g}" / f"seed{args.seed}"
    return TrainRun(out, MODEL, config, args.seed, args.steps, settings, command, kind="exploration", network=network)


def landmark_run(args: argparse.Namespace, command: str) -> TrainRun:
    """The landmark-task run of the command line (``--task landmark``).

    Raises:
        ValueError: For exploration-only flags or a bad task option.

    """
    if args.model == MODEL:
        raise ValueError(f"--model {MODEL} is the exploration task's; pass --task exploration")
    given = [flag_name(k) for k in EXPLORATION_ONLY if getattr(args, k) is not None]
    if args.separate_extractors:
        given.append("--separate-extractors")
    if args.centre_on_agent:
        given.append("--centre-on-agent")
    if args.time_input:
        given.append("--time-input")
    if given:
        raise ValueError(f"{', '.join(given)} are for --task exploration only")
    args.model = args.model or "ppo-att"
    counts = tuple(sorted(set(args.landmarks)))
    sensor_model = args.sensor_model or "paper"
    if sensor_model != "paper" and args.fov_shape is None and args.fov_size is None:
        # A twin sees the camera footprint; without FoV flags, train with it.
        args.fov_shape, args.fov_size = "square", load_calibration(sensor_model).footprint_half_side
    task = training_task(
        counts,
        horizon=args.horizon,
        bound=args.bound,
        fov_shape=args.fov_shape,
        fov_size=args.fov_size,
        motion_noise=args.motion_noise,
        high_info_prob=args.high_info_prob,
    )
    label = "-".join(map(str, counts))
    out = args.out or Path("runs") / args.model / f"n{label}" / f"seed{args.seed}"
    return TrainRun(
        out,
        args.model,
        task,
        args.seed,
        args.steps,
        settings_from_args(args),
        command,
        landmark_counts=counts if len(counts) > 1 else None,
        count_sampling=args.count_sampling or "episode",
        advantage_norm=args.advantage_norm or "batch",
        count_input=bool(args.count_input),
        sensor_model=sensor_model,
    )


def checked_exploration_run(args: argparse.Namespace, command: str) -> TrainRun:
    """The exploration run of the command line (``--task exploration``).

    Raises:
        ValueError: For a landmark model or a bad exploration option.

    """
    if args.model not in (None, MODEL):
        raise ValueError(f"the exploration task trains {MODEL}, not --model {args.model}")
    return exploration_run(args, command)


def summary(run: TrainRun, manifest: dict[str, Any]) -> str:
    """The closing line of a complete run."""
    final = manifest["final_validation"]
    what = f"n={'-'.join(map(str, run.landmark_counts or (run.task.n_landmarks,)))}"
    extra = f"MAE {final['mae']:.3f}"
    if run.kind == "exploration":
        what, extra = f"rho={run.task.rho:g}", f"coverage {final['coverage']:.3f}, {extra}"
    return (
        f"complete: {run.model} {what} seed={run.seed}: {manifest['steps']} steps in "
        f"{manifest['wall_time_s']:.0f} s; best validation reward {manifest['best_validation']['reward_mean']:.2f}, "
        f"final {final['reward_mean']:.2f} ({extra}); model at {run.best_model}"
    )


def main(argv: list[str] | None = None) -> int:
    """Train (or resume, or complete) one run; returns the exit code (2 for bad input)."""
    args = parse_args(argv)
    command = shlex.join(["python", "scripts/train.py", *map(str, sys.argv[1:] if argv is None else argv)])
    build = checked_exploration_run if args.task == "exploration" else landmark_run
    try:
        run = build(args, command)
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
