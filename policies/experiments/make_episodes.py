"""Draw the test episode file with the task distributions of docs/METHOD.md §1 (seeded, reproducible).

Usage:
    python scripts/make_episodes.py --out policies/pretrained/episodes.json --seed 2023
    python scripts/make_episodes.py --out policies/pretrained/episodes_large.json --seed 1216 --landmarks 12 16
"""

from pathlib import Path

from policies.episodes import EPISODES_FILE, TEST_SEED, episode_document, generate_episode_sets
from policies.experiments import cli
from sim.io import atomic_write_json


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit code (2 for bad input)."""
    p = cli.Parser(prog="make_episodes.py", description=__doc__)
    p.add_argument("--out", type=Path, default=EPISODES_FILE)
    p.add_argument("--seed", type=cli.non_negative_int, default=TEST_SEED)
    p.add_argument("--episodes", type=cli.positive_int, default=30, help="episodes per configuration")
    p.add_argument("--landmarks", type=cli.positive_int, nargs="+", default=[3, 5, 8])
    try:
        args = p.parse_args(argv)
        if args.out.is_dir():
            raise ValueError(f"--out {args.out} is a folder; give the episode file's path")
        args.out.parent.mkdir(parents=True, exist_ok=True)
        sets = generate_episode_sets(args.landmarks, args.episodes, args.seed)
        atomic_write_json(args.out, episode_document(sets))
    except OSError as exc:
        return cli.fail(ValueError(f"episode file {args.out} cannot be written: {exc.strerror or exc}"))
    except ValueError as exc:
        return cli.fail(exc)
    print(f"wrote {args.episodes} episodes for {args.landmarks} landmarks to {args.out} (seed {args.seed})")
    return 0
