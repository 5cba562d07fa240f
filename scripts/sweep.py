"""Train a family of policies from a sweep file on Ray Tune, resumably, and tabulate the results.

The command line of :mod:`policies.experiments.sweep` with its trials on Ray Tune
(``scripts/ray_backend.py``); ``--help`` lists the flags, ``policies/sweeps.py`` the file format.

Examples:
    python scripts/sweep.py scripts/sweeps/example.toml
    python scripts/sweep.py scripts/sweeps/pretrained.toml --runs runs --families ppo-att --workers 2

"""

import sys

from policies.experiments.sweep import main

from ray_backend import TuneBackend

if __name__ == "__main__":
    sys.exit(main(runner=TuneBackend()))
