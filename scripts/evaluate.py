"""Evaluate trained policies on fixed test episodes with the SPEC §3 protocol.

For every configuration of the episode file and every model, the three seed
models (0, 10, 100) run 10 episodes each (seed index i runs episodes 10i … 10i+9)
with deterministic actions and seeded noise. Writes ``DIR/results.json``,
``DIR/table.md`` (beside the paper's Table I) and ``DIR/trajectories_<model>_n<N>.png``.

Examples:
    python scripts/evaluate.py --episodes policies/pretrained/episodes.json --models ppo-att ppo-mlp --out outputs/eval
    python scripts/evaluate.py --train-landmarks 5 --models ppo-att --out outputs/att5-everywhere

"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from policies.evaluation import (
    EPISODES_FILE,
    PRETRAINED_DIR,
    SEEDS,
    checkpoint_path,
    evaluate_actors,
    load_episode_file,
    load_policy,
    markdown_table,
    model_actor,
    result_row,
    save_trajectory_figure,
)
from sim.config import FOV_SHAPES
from sim.io import atomic_write_json, atomic_write_text, ensure_writable_dir
from sim.landmark_env import observation_space


def trained_sensor(checkpoint: Path) -> dict:
    """FoV settings a checkpoint was trained with (from its manifest; SPEC defaults otherwise)."""
    manifest = checkpoint.with_name("manifest.json")
    if manifest.is_file():
        sensor = json.loads(manifest.read_text()).get("task", {}).get("sensor", {})
        return {k: sensor[k] for k in ("fov_shape", "fov_size", "sigma", "kappa") if k in sensor}
    return {}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="episode file (SPEC §3 schema)")
    p.add_argument("--models", nargs="+", default=["ppo-att", "ppo-mlp"], help="model folders under --checkpoints")
    p.add_argument("--out", type=Path, default=Path("outputs/eval"), help="output folder")
    p.add_argument("--checkpoints", type=Path, default=PRETRAINED_DIR, help="root of <model>/n<N>/seed<S>/model.zip")
    p.add_argument(
        "--train-landmarks",
        type=str,
        default=None,
        help="run the checkpoints of folder n<N> (e.g. 5, or 3-4-5-6-7-8 for the mixed-count model) on every "
        "configuration (attention models serve any N)",
    )
    p.add_argument("--motion-noise", type=float, default=0.0, help="motion noise std per axis per step, m")
    p.add_argument("--landmarks", type=int, nargs="+", default=None, help="only these configurations")
    p.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="seed models (default 0 10 100)")
    p.add_argument("--fov-shape", choices=FOV_SHAPES, default=None, help="default: as trained (manifest)")
    p.add_argument("--fov-size", type=float, default=None, help="default: as trained (manifest)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if not (args.motion_noise >= 0):
            raise ValueError(f"--motion-noise must be >= 0, got {args.motion_noise}")
        if args.train_landmarks is not None and not all(
            part.isdigit() and int(part) > 0 for part in args.train_landmarks.split("-")
        ):
            raise ValueError(
                f"--train-landmarks must be a count like 5 or counts like 3-5-8, got {args.train_landmarks}"
            )
        sets = load_episode_file(args.episodes)
        if args.landmarks:
            missing = sorted(set(args.landmarks) - set(sets))
            if missing:
                raise ValueError(f"{args.episodes} has no configuration for {missing} landmarks; has {sorted(sets)}")
            sets = {n: sets[n] for n in args.landmarks}
        # Check every checkpoint before running anything, so a typo costs nothing.
        plan = []
        for model in args.models:
            for n, episode_set in sets.items():
                paths = [checkpoint_path(model, args.train_landmarks or n, s, args.checkpoints) for s in args.seeds]
                for path in paths:
                    if not path.is_file():
                        raise ValueError(f"checkpoint {path} does not exist (train it with scripts/train.py)")
                plan.append((model, n, episode_set, paths))
        out = ensure_writable_dir(args.out)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    rows = []
    for model, n, episode_set, paths in plan:
        sensor = trained_sensor(paths[0])
        if args.fov_shape:
            sensor["fov_shape"] = args.fov_shape
        if args.fov_size:
            sensor["fov_size"] = args.fov_size
        task = episode_set.task(motion_noise=args.motion_noise, **sensor)
        try:
            policies = [load_policy(p, observation_space(task)) for p in paths]
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        results = evaluate_actors([model_actor(m) for m in policies], episode_set, task)
        row = result_row(model, n, args.motion_noise, results)
        if args.train_landmarks:
            label = args.train_landmarks
            row["train_landmarks"] = int(label) if label.isdigit() else label
        rows.append(row)
        save_trajectory_figure(
            out / f"trajectories_{model}_n{n}.png",
            results,
            task,
            f"{model}, {n} landmarks (trained on {args.train_landmarks or n})",
        )
        print(f"{model:>10} n={n}: reward {row['reward_mean']:.2f} ± {row['reward_std']:.2f}, MAE {row['mae']:.3f}")
    atomic_write_json(out / "results.json", {"results": rows})
    atomic_write_text(out / "table.md", markdown_table(rows))
    print(f"wrote {out / 'results.json'}, {out / 'table.md'} and trajectory figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
