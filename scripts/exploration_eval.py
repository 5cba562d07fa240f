"""Evaluate the joint exploration baselines (and trained models) on fixed test layouts.

The committed joint policies (policies/pretrained/ppo-joint-rho<RHO>/seed<S>/, three
seeds per ρ) run beside the baselines as ``ppo-joint``, each seed model on its share of
the layouts (seed i: layouts 10i … 10i+9), as the landmark protocol does.

Writes results.json (rows {method, rho, coverage, map_error, mae, reward_mean, reward_land,
reward_map, episodes}), results.md, coverage.png and snapshots_<method>.png (Fig. 5 style)
into --out, staged so the folder never mixes two runs.

Usage:
    python scripts/exploration_eval.py --episodes policies/pretrained/exploration_episodes.json \
        --out outputs/exploration
    python scripts/exploration_eval.py --out outputs/exploration --model mine:0.2=runs/ppo-joint/rho0.2/seed0/model.zip
    python scripts/exploration_eval.py --env mujoco --out outputs/exploration-mujoco
    python scripts/exploration_eval.py --env mujoco --fidelity ideal realistic harsh --video \
        --out outputs/exploration-mujoco
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from policies.experiments.exploration import (
    EPISODES_FILE,
    PRETRAINED_DIR,
    RHOS,
    SEEDS,
    evaluate,
    load_layouts,
    load_pretrained,
    write_outputs,
)
from policies.exploration_baselines import BASELINES, REFERENCES
from sim.io import check_output_location, staged_dir


def parse_model(spec: str) -> tuple[str, float, Path]:
    """``NAME:RHO=PATH`` -> (name, rho, path)."""
    try:
        head, path = spec.split("=", 1)
        name, rho = head.split(":", 1)
        return name, float(rho), Path(path)
    except ValueError:
        raise ValueError(f"--model must be NAME:RHO=PATH (e.g. ppo-joint:0.2=run/model.zip), got {spec!r}") from None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="layout file")
    p.add_argument("--out", type=Path, required=True, help="output folder (replaced as a whole)")
    p.add_argument(
        "--methods",
        nargs="*",
        default=list(BASELINES),
        choices=BASELINES + REFERENCES,
        help=f"methods besides the trained policies (default {' '.join(BASELINES)}; "
        "cem, icr: the slower reference planners, docs/EXPLORATION.md)",
    )
    p.add_argument("--rho", type=float, nargs="+", default=list(RHOS))
    p.add_argument("--model", action="append", default=[], help="NAME:RHO=PATH of a trained joint model")
    p.add_argument("--limit", type=int, default=None, help="use only the first N layouts")
    p.add_argument("--figure-episode", type=int, default=0)
    p.add_argument(
        "--pretrained",
        type=Path,
        default=PRETRAINED_DIR,
        help="folder of the committed ppo-joint-rho<RHO>/seed<S>/model.zip (default policies/pretrained)",
    )
    p.add_argument("--no-pretrained", action="store_true", help="leave the committed joint policies out")
    p.add_argument(
        "--env",
        choices=("2d", "mujoco"),
        default="2d",
        help="2d: JointExploration2D-v0; mujoco: the MuJoCo scene (obstacle meshes, map and landmarks from "
        "the rendered camera), "
        "comparing its map error with the 2-D one on the same layouts",
    )
    p.add_argument("--video", action="store_true", help="with --env mujoco: also write a video of one episode")
    p.add_argument(
        "--fidelity",
        nargs="+",
        default=None,
        metavar="PRESET",
        help="with --env mujoco: sensor presets ideal / realistic / harsh (default realistic)",
    )
    args = p.parse_args(argv)
    try:
        layouts = load_layouts(args.episodes)[: args.limit]
        if not 0 <= args.figure_episode < len(layouts):
            raise ValueError(f"--figure-episode must be in [0, {len(layouts)})")
        if any(not 0.0 <= r <= 1.0 for r in args.rho):
            raise ValueError("--rho values must lie in [0, 1]")
        if args.fidelity is not None and args.env != "mujoco":
            raise ValueError("--fidelity needs --env mujoco")
        specs = [parse_model(s) for s in args.model]
        for _, _, path in specs:
            if not path.is_file():
                raise ValueError(f"model {path} does not exist")
        check_output_location(args.out)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    models: dict[str, dict[float, object]] = {}
    if not args.no_pretrained:
        pretrained = load_pretrained([r for r in args.rho], SEEDS, args.pretrained)
        if pretrained:
            models["ppo-joint"] = pretrained
    if args.env == "mujoco":
        from sim.mujoco.exploration_eval import main_mujoco

        return main_mujoco(args, layouts, models)
    if specs:
        from stable_baselines3 import PPO

        for name, rho, path in specs:
            models.setdefault(name, {})[rho] = PPO.load(path, device="cpu")
    rhos = sorted(set(args.rho) | {rho for _, rho, _ in specs})
    results = evaluate(layouts, args.methods, rhos, models, figure_episode=args.figure_episode, progress=print)
    meta = {
        "episodes_file": str(args.episodes),
        "models": {f"{n}:{r}": str(p) for n, r, p in specs},
        "pretrained": {str(r): str(args.pretrained) for r in models.get("ppo-joint", {})},
    }
    with staged_dir(args.out) as stage:
        write_outputs(results, layouts, stage, figure_episode=args.figure_episode, meta=meta)
    print(f"wrote {args.out}/results.json, results.md, coverage.png, reward_terms.png, snapshots_*.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
