"""Draw the test episode file with the task distributions of docs/METHOD.md §1 (seeded, reproducible).

The command line of :mod:`policies.experiments.make_episodes`; ``--help`` lists the flags.
"""

from policies.experiments.make_episodes import main

if __name__ == "__main__":
    raise SystemExit(main())
