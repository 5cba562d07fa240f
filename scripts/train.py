"""Train a PPO-att or PPO-mlp policy on the 2-D landmark localization task.

Examples:
    python scripts/train.py --model ppo-att --landmarks 5 --seed 0
    python scripts/train.py --model ppo-mlp --landmarks 8 --steps 200000 --out runs/mlp8

Rerunning the same command after an interruption (Ctrl-C or a killed process)
resumes from the last atomic checkpoint with the step count carried on; pass
``--fresh`` to start over. The run folder holds ``checkpoint.zip`` (latest),
``model.zip`` (best on the validation episodes), ``manifest.json`` and
TensorBoard logs under ``tb/``.

"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from policies.networks import MODELS
from policies.training import PPOSettings, TrainRun, train, with_overrides
from sim.config import FOV_SHAPES
from sim.io import ensure_writable_dir
from sim.landmark_env import make_task

DEFAULT_STEPS = 1_000_000
"""SPEC §2: one million environment steps per model."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", choices=MODELS, default="ppo-att")
    p.add_argument(
        "--landmarks",
        type=int,
        nargs="+",
        default=[5],
        help="number of landmarks (default 5); several (e.g. 3 5 8) train one PPO-att model on a mix",
    )
    p.add_argument("--horizon", type=int, default=None, help="steps per episode (default: SPEC preset)")
    p.add_argument("--bound", type=float, default=None, help="landmark area half-width, m (default: SPEC preset)")
    p.add_argument("--fov-shape", choices=FOV_SHAPES, default="disc")
    p.add_argument("--fov-size", type=float, default=2.0, help="disc radius or square half-side, m")
    p.add_argument("--motion-noise", type=float, default=0.0, help="motion noise std per axis per step, m")
    p.add_argument(
        "--high-info-prob",
        type=float,
        default=0.0,
        help="beyond the paper: probability that an episode starts with one landmark at information 25",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="environment steps (default 1e6)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/<model>/n<N>/seed<S>)")
    p.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint and start over")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    ppo = p.add_argument_group("PPO settings (defaults: the project's fast setup)")
    defaults = PPOSettings()
    for name, kind in [
        ("n_envs", int),
        ("n_steps", int),
        ("batch_size", int),
        ("n_epochs", int),
        ("learning_rate", float),
        ("lr_final_fraction", float),
        ("gamma", float),
        ("gae_lambda", float),
        ("clip_range", float),
        ("ent_coef", float),
        ("log_std_init", float),
        ("torch_threads", int),
        ("eval_every", int),
        ("checkpoint_every", int),
    ]:
        flag = "--" + name.replace("_", "-")
        ppo.add_argument(flag, type=kind, default=None, help=f"default {getattr(defaults, name)}")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if args.steps <= 0:
            raise ValueError(f"--steps must be positive, got {args.steps}")
        counts = tuple(sorted(set(args.landmarks)))
        task = make_task(
            max(counts),
            horizon=args.horizon,
            bound=args.bound,
            fov_shape=args.fov_shape,
            fov_size=args.fov_size,
            motion_noise=args.motion_noise,
            high_info_prob=args.high_info_prob,
        )
        settings = with_overrides(
            PPOSettings(),
            **{k: getattr(args, k) for k in PPOSettings.__dataclass_fields__ if hasattr(args, k)},
        )
        if len(counts) > 1 and (args.horizon is not None or args.bound is not None):
            raise ValueError("--horizon and --bound follow the SPEC presets when training on several counts")
        label = "-".join(map(str, counts))
        out = args.out or Path("runs") / args.model / f"n{label}" / f"seed{args.seed}"
        ensure_writable_dir(out)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    command = shlex.join(["python", "scripts/train.py", *(sys.argv[1:] if argv is None else argv)])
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
    try:
        manifest = train(run, resume=not args.fresh, progress_bar=not args.no_progress)
    except KeyboardInterrupt:
        return 130
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    final = manifest["final_validation"]
    print(
        f"{args.model} n={label} seed={args.seed}: {manifest['steps']} steps in "
        f"{manifest['wall_time_s']:.0f} s; best validation reward {manifest['best_validation']['reward_mean']:.2f}, "
        f"final {final['reward_mean']:.2f} (MAE {final['mae']:.3f}); model at {run.best_model}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
