"""Draw the joint exploration test layouts (landmarks in [20, 25]², seeded, reproducible).

Usage:
    python scripts/make_exploration_episodes.py --out policies/pretrained/exploration_episodes.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from policies.experiments.exploration import EPISODES_FILE, LAYOUT_SEED, generate_layouts
from sim.io import atomic_write_json, ensure_writable_dir


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit code (2 for bad input)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=EPISODES_FILE)
    p.add_argument("--seed", type=int, default=LAYOUT_SEED)
    p.add_argument("--episodes", type=int, default=30)
    args = p.parse_args(argv)
    try:
        if args.episodes <= 0:
            raise ValueError("--episodes must be positive")
        ensure_writable_dir(args.out.parent)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    atomic_write_json(args.out, generate_layouts(args.episodes, args.seed))
    print(f"wrote {args.episodes} exploration layouts to {args.out} (seed {args.seed})")
    return 0
