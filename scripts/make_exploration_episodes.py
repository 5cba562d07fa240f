"""Draw the joint exploration test layouts (landmarks in [20, 25]², seeded, reproducible).

The command line of :mod:`policies.experiments.make_exploration_episodes`; ``--help`` lists the flags.
"""

from policies.experiments.make_exploration_episodes import main

if __name__ == "__main__":
    raise SystemExit(main())
