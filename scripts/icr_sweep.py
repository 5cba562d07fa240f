"""iCR sensitivity sweep on selection episodes (initial range, step size, iterations, restarts).

The command line of :mod:`policies.experiments.icr_sweep`; ``--help`` lists the flags.

Examples:
    python scripts/icr_sweep.py --out outputs/icr_sweep
    python scripts/icr_sweep.py --out /tmp/s --landmarks 3 --episodes 4 --restarts 1 4 --no-joint --noise without

"""

import sys

from policies.experiments.icr_sweep import main

if __name__ == "__main__":
    sys.exit(main())
