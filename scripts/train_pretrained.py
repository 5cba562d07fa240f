"""Rebuild the committed pretrained policies in policies/pretrained/ from scripts/sweeps/pretrained.toml.

The command line of :mod:`policies.experiments.train_pretrained`; ``--workers N`` trains
N at once on Ray Tune (the installed runner, ``scripts/active_perception_ray.py``); ``--help`` lists the flags.
"""

import sys

from policies.experiments.train_pretrained import main

if __name__ == "__main__":
    sys.exit(main())
