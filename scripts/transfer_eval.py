"""Sim-to-sim transfer: the same PPO-att policy on the same episodes in 2-D and in MuJoCo.

The command line of :mod:`policies.experiments.transfer`; ``--help`` lists the outputs and flags.
``--workers N`` (and ``--address``) run the shards on Ray, each MuJoCo worker with its own
GL context (the installed backend, ``scripts/active_perception_ray.py``).

    python scripts/transfer_eval.py --landmarks 5 --out outputs/transfer
    python scripts/transfer_eval.py --landmarks 5 --workers 2 --out outputs/transfer
"""

import sys

from policies.experiments.transfer import main

if __name__ == "__main__":
    sys.exit(main())
