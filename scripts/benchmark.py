"""Throughput figures, each measured against its baseline in the same run.

The command line of :mod:`policies.experiments.benchmark`; ``--help`` lists the flags.
"""

import sys

from policies.experiments.benchmark import main

if __name__ == "__main__":
    sys.exit(main())
