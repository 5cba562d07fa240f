"""Rebuild the committed pretrained policies in policies/pretrained/.

The command line of :mod:`policies.experiments.train_pretrained`; ``--help`` lists the flags.
"""

import sys

from policies.experiments.train_pretrained import main

if __name__ == "__main__":
    sys.exit(main())
