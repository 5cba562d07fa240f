"""Time to quality of each trial of a sweep file, one trial at a time in this process.

The command line of :mod:`policies.experiments.time_to_quality`; ``--help`` lists the flags.

Examples:
    python scripts/time_to_quality.py scripts/sweeps/time_to_quality.toml --out outputs/ttq
    python scripts/time_to_quality.py scripts/sweeps/time_to_quality.toml --families committed --full

"""

import sys

from policies.experiments.time_to_quality import main

if __name__ == "__main__":
    sys.exit(main())
