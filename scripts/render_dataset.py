"""Render a labelled RGB-D dataset (RGB, 16-bit depth, instance masks, BOP-like JSON) of an authored scene.

The command line of :mod:`policies.experiments.render_dataset`; ``--help`` lists the outputs and flags.
``--workers N`` (and ``--address``) render the chunks on Ray, each worker with its own GL context.

    python scripts/render_dataset.py --scene my_scene --frames 1000 --out outputs/dataset
    python scripts/render_dataset.py --scene my_scene --frames 1000 --workers 2 --out outputs/dataset
"""

import sys

from policies.experiments.render_dataset import main

if __name__ == "__main__":
    sys.exit(main())
