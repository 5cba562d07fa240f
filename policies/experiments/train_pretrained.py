"""Train and export the committed pretrained policies (resumable; skips finished ones).

Each model is trained by the training library (:func:`policies.training.train`,
what ``scripts/train.py`` runs) with the committed defaults into
``runs/<name>/n<N>/seed<S>`` and its best model is exported, without optimizer
state, with its training state and manifest to
``policies/pretrained/<name>/n<N>/seed<S>/``. Rerunning resumes an interrupted
training, completes a finished one that was killed before its manifest, and
exports what is not exported yet.

Usage:
    python scripts/train_pretrained.py --groups ppo-att ppo-mlp [--landmarks 3 5 8] [--seeds 0 10 100]
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from policies.evaluation import PRETRAINED_DIR, SEEDS, checkpoint_path
from policies.settings import PPOSettings, with_overrides
from policies.training import DEFAULT_STEPS, TrainingInterrupted, TrainRun, export_run, train, training_task

GROUPS: dict[str, dict[str, Any]] = {
    "ppo-att": {"model": "ppo-att"},
    "ppo-mlp": {"model": "ppo-mlp"},
    "ppo-att-square": {"model": "ppo-att", "fov_shape": "square", "fov_size": 2.0},
    "ppo-att-noise": {"model": "ppo-att", "motion_noise": 0.2},
    "ppo-mlp-noise": {"model": "ppo-mlp", "motion_noise": 0.2},
    "ppo-att-mixed": {"model": "ppo-att"},
    "ppo-att-prior": {"model": "ppo-att", "high_info_prob": 0.5},
}
"""Pretrained model families: folder name -> model and task options (``scripts/train.py`` flags)."""


def group_run(
    group: str, counts: list[int], seed: int, out: Path, steps: int, settings: PPOSettings, command_tail: list[str]
) -> TrainRun:
    """The training run of one pretrained model of ``group``."""
    options = dict(GROUPS[group])
    model = options.pop("model")
    flags = ["--model", model]
    for key, value in options.items():
        flags += ["--" + key.replace("_", "-"), str(value)]
    flags += ["--landmarks", *map(str, counts), "--seed", str(seed), "--out", str(out), *command_tail, "--no-progress"]
    return TrainRun(
        out,
        model,
        training_task(counts, **options),
        seed,
        steps,
        settings,
        shlex.join(["python", "scripts/train.py", *flags]),
        landmark_counts=tuple(counts) if len(counts) > 1 else None,
    )


def main(argv: list[str] | None = None) -> int:
    """Train and export the chosen pretrained families; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--groups", nargs="+", choices=sorted(GROUPS), default=["ppo-att", "ppo-mlp"])
    p.add_argument("--landmarks", type=int, nargs="+", default=[3, 5, 8])
    p.add_argument(
        "--mixed-counts",
        type=int,
        nargs="+",
        default=[3, 4, 5, 6, 7, 8],
        help="landmark counts of the ppo-att-mixed family (one model serves them all)",
    )
    p.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    p.add_argument("--runs", type=Path, default=Path("runs"), help="where the training runs go (default runs)")
    p.add_argument(
        "--dest",
        type=Path,
        default=PRETRAINED_DIR,
        help="where the exported models go (default policies/pretrained)",
    )
    p.add_argument(
        "--steps", type=int, default=DEFAULT_STEPS, help=f"environment steps per model (default {DEFAULT_STEPS})"
    )
    p.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch threads per training (the committed models: 1 each, two queues side by side; "
        f"default {PPOSettings().torch_threads})",
    )
    args = p.parse_args(argv)
    tail = [] if args.steps == DEFAULT_STEPS else ["--steps", str(args.steps)]
    if args.torch_threads is not None:
        tail += ["--torch-threads", str(args.torch_threads)]
    try:
        settings = with_overrides(PPOSettings(), torch_threads=args.torch_threads)
        for group in args.groups:
            mixed = group.endswith("-mixed")
            all_counts = [sorted(set(args.mixed_counts))] if mixed else [[n] for n in args.landmarks]
            for counts in all_counts:
                label = "-".join(map(str, counts))
                for seed in args.seeds:
                    dest = checkpoint_path(group, label, seed, args.dest)
                    if dest.is_file() and dest.with_name("manifest.json").is_file():
                        print(f"{dest} exists; skipping")
                        continue
                    out = args.runs / group / f"n{label}" / f"seed{seed}"
                    run = group_run(group, counts, seed, out, args.steps, settings, tail)
                    train(run, resume=True, progress_bar=False)
                    export_run(out, dest)
                    print(f"exported {dest}")
    except TrainingInterrupted as exc:
        print(f"stopped at step {exc.steps} (checkpointed); rerun the same command to resume", file=sys.stderr)
        return 128 + exc.signum
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
