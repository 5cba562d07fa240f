"""Render a MuJoCo episode headlessly: frames (RGB, depth, segmentation), an episode log and a video.

The command line of :mod:`policies.experiments.render_episode`; ``--help`` lists the flags.
"""

import sys

from policies.experiments.render_episode import main

if __name__ == "__main__":
    sys.exit(main())
