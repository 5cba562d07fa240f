"""Draw the test episode file with SPEC §1's distributions (seeded, reproducible).

Usage:
    python scripts/make_episodes.py --out policies/pretrained/episodes.json --seed 2023
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from policies.evaluation import EPISODES_FILE, episode_document, generate_episode_sets
from sim.io import atomic_write_json, ensure_writable_dir

TEST_SEED = 2023
"""Seed of the committed test layouts."""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=EPISODES_FILE)
    p.add_argument("--seed", type=int, default=TEST_SEED)
    p.add_argument("--episodes", type=int, default=30, help="episodes per configuration")
    p.add_argument("--landmarks", type=int, nargs="+", default=[3, 5, 8])
    args = p.parse_args(argv)
    try:
        if args.episodes <= 0 or any(n <= 0 for n in args.landmarks):
            raise ValueError("--episodes and --landmarks must be positive")
        ensure_writable_dir(args.out.parent)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sets = generate_episode_sets(args.landmarks, args.episodes, args.seed)
    atomic_write_json(args.out, episode_document(sets))
    print(f"wrote {args.episodes} episodes for {args.landmarks} landmarks to {args.out} (seed {args.seed})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
