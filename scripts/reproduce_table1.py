"""Reproduce the paper's Table I, with the planning baselines, on fixed test episodes.

The command line of :mod:`policies.experiments.table1`; ``--help`` lists the methods and flags.
``--workers N`` (and ``--address``) run the shards on Ray (the installed backend, ``scripts/active_perception_ray.py``).

Examples:
    python scripts/reproduce_table1.py --episodes policies/pretrained/episodes.json --out outputs/table1
    python scripts/reproduce_table1.py --out /tmp/t1 --landmarks 3 --methods random greedy icr --episodes-limit 3
    python scripts/reproduce_table1.py --out outputs/table1 --workers 2

"""

import sys

from policies.experiments.table1 import main

if __name__ == "__main__":
    sys.exit(main())
