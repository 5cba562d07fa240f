"""Train a family of policies from a sweep file, resumably, and tabulate the results.

The command line of :mod:`policies.experiments.sweep`; ``--workers N`` (or ``--address``)
run its trials on Ray Tune (the installed runner, ``scripts/active_perception_ray.py``); ``--help``
lists the flags, ``policies/sweeps.py`` the file format.

Examples:
    python scripts/sweep.py scripts/sweeps/example.toml
    python scripts/sweep.py scripts/sweeps/example.toml --workers 2
    python scripts/sweep.py scripts/sweeps/pretrained.toml --runs runs --families ppo-att --workers 2

"""

import sys

from policies.experiments.sweep import main

if __name__ == "__main__":
    sys.exit(main())
