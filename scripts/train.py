"""Train a PPO-att or PPO-mlp policy on the 2-D landmark localization task (resumable).

The command line of :mod:`policies.experiments.train`; ``--help`` lists the flags.
"""

import sys

from policies.experiments.train import main

if __name__ == "__main__":
    sys.exit(main())
