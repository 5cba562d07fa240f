"""Evaluate trained policies on fixed test episodes (docs/METHOD.md §6 protocol).

The command line of :mod:`policies.experiments.evaluate`; ``--help`` lists the flags.
``--workers N`` (and ``--address``) run the shards on Ray (the installed backend, ``scripts/active_perception_ray.py``).

Examples:
    python scripts/evaluate.py --episodes policies/pretrained/episodes.json --models ppo-att ppo-mlp --out outputs/eval
    python scripts/evaluate.py --train-landmarks 5 --models ppo-att --out outputs/att5-everywhere
    python scripts/evaluate.py --models ppo-att ppo-mlp --workers 2 --out outputs/eval

"""

import sys

from policies.experiments.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
