"""Render a labelled RGB-D dataset (RGB, 16-bit depth, instance masks, BOP-like JSON) of an authored scene.

The command line of :mod:`policies.experiments.render_dataset`; ``--help`` lists the outputs and flags.

    python scripts/render_dataset.py --scene my_scene --frames 1000 --out outputs/dataset
"""

import sys

from policies.experiments.render_dataset import main

if __name__ == "__main__":
    sys.exit(main())
