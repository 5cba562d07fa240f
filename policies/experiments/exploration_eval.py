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
from pathlib import Path

from policies.experiments import cli
from policies.experiments.exploration import (
    EPISODES_FILE,
    PRETRAINED_DIR,
    RHOS,
    SEEDS,
    evaluate,
    load_joint_model,
    load_layouts,
    load_pretrained,
    write_outputs,
)
from policies.experiments.world import add_world_flags, world_kwargs
from policies.exploration_baselines import BASELINES, METHODS, check_method
from sim.io import check_output_location, staged_dir


def parse_model(spec: str) -> tuple[str, float, Path]:
    """``NAME:RHO=PATH`` -> (name, rho, path).

    Raises:
        ValueError: For another form or a ρ that is not a number in [0, 1].

    """
    try:
        head, path = spec.split("=", 1)
        name, rho = head.split(":", 1)
        value = float(rho)
    except ValueError:
        raise ValueError(f"--model must be NAME:RHO=PATH (e.g. ppo-joint:0.2=run/model.zip), got {spec!r}") from None
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"--model {spec!r}: RHO must lie in [0, 1]")
    return name, value, Path(path)


def method_name(text: str) -> str:
    """An exploration method of ``--methods`` (:func:`policies.exploration_baselines.check_method`)."""
    try:
        return check_method(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    p = cli.Parser(
        prog="exploration_eval.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="layout file")
    p.add_argument("--out", type=Path, required=True, help="output folder (replaced as a whole)")
    p.add_argument(
        "--methods",
        nargs="*",
        default=list(BASELINES),
        type=method_name,
        metavar="METHOD",
        help=f"methods besides the trained policies, of {' '.join(METHODS)} (default {' '.join(BASELINES)}; "
        "receding-cem, joint-gradient-plan: the slower reference planners, docs/EXPLORATION.md)",
    )
    p.add_argument("--rho", type=float, nargs="+", default=list(RHOS))
    p.add_argument("--model", action="append", default=[], help="NAME:RHO=PATH of a trained joint model")
    p.add_argument("--limit", type=cli.positive_int, default=None, help="use only the first LIMIT layouts (>= 1)")
    p.add_argument("--figure-episode", type=cli.non_negative_int, default=0)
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
    add_world_flags(p, scene=False, distractors=False)
    return p


def plan(argv: list[str] | None) -> tuple[argparse.Namespace, list, list, dict]:
    """Parse the flags and load every input: layouts, the committed and the ``--model`` policies.

    Returns:
        ``(args, layouts, specs, models)``.

    Raises:
        ValueError: Naming the first bad flag or input (one line).

    """
    args = build_parser().parse_args(argv)
    layouts = load_layouts(args.episodes)[: args.limit]
    if args.figure_episode >= len(layouts):
        raise ValueError(f"--figure-episode must be in [0, {len(layouts)}): the run has {len(layouts)} layouts")
    if any(not 0.0 <= r <= 1.0 for r in args.rho):
        raise ValueError("--rho values must lie in [0, 1]")
    if args.fidelity is not None and args.env != "mujoco":
        raise ValueError("--fidelity needs --env mujoco")
    args.world = world_kwargs(args)
    if args.world and args.env != "mujoco":
        raise ValueError("--objects / --scene (the MuJoCo world) need --env mujoco")
    specs = [parse_model(s) for s in args.model]
    check_output_location(args.out)
    models: dict[str, dict[float, object]] = {}
    if not args.no_pretrained:
        models["ppo-joint"] = load_pretrained(list(args.rho), SEEDS, args.pretrained)
    for name, rho, path in specs:
        try:
            models.setdefault(name, {})[rho] = load_joint_model(path)
        except ValueError as exc:
            raise ValueError(f"--model {name}:{rho}: {exc}") from None
    return args, layouts, specs, models


def main(argv: list[str] | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr for a bad flag or input (nothing written)."""
    try:
        args, layouts, specs, models = plan(argv)
    except ValueError as exc:
        return cli.fail(exc)
    if args.env == "mujoco":
        from policies.experiments.exploration_mujoco import main_mujoco

        return main_mujoco(args, layouts, models)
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
