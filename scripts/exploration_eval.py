"""Evaluate the joint exploration baselines and trained models: ``policies/experiments/exploration_eval.py``."""

import sys

from policies.experiments.exploration_eval import main

if __name__ == "__main__":
    sys.exit(main())
