"""Rebuild the committed pretrained policies in policies/pretrained/ from scripts/sweeps/pretrained.toml.

The command line of :mod:`policies.experiments.train_pretrained`, its trainings on Ray Tune
(``scripts/ray_backend.py``; ``--workers N`` trainings at once); ``--help`` lists the flags.
"""

import sys

from policies.experiments.train_pretrained import main

from ray_backend import TuneBackend

if __name__ == "__main__":
    sys.exit(main(runner=TuneBackend()))
