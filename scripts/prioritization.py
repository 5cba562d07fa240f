"""Non-uniform initial information (paper Fig. 4): is the well-known landmark left for last.

The command line of :mod:`policies.experiments.prioritization`; ``--help`` lists the metrics and flags.

Examples:
    python scripts/prioritization.py --out outputs/prioritization
    python scripts/prioritization.py --out /tmp/prio --methods ppo-att icr greedy --landmarks 8

"""

import sys

from policies.experiments.prioritization import main

if __name__ == "__main__":
    sys.exit(main())
