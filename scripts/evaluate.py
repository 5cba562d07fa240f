"""Evaluate trained policies on fixed test episodes (docs/METHOD.md §6 protocol).

The command line of :mod:`policies.experiments.evaluate`; ``--help`` lists the flags.

Examples:
    python scripts/evaluate.py --episodes policies/pretrained/episodes.json --models ppo-att ppo-mlp --out outputs/eval
    python scripts/evaluate.py --train-landmarks 5 --models ppo-att --out outputs/att5-everywhere

"""

import sys

from policies.experiments.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
