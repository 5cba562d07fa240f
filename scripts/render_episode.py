"""Render a MuJoCo episode headlessly: frames (RGB, depth, segmentation), an episode log and a video.

The command line of :mod:`sim.mujoco.render_episode`; ``--help`` lists the flags.
"""

import sys

from sim.mujoco.render_episode import main

if __name__ == "__main__":
    sys.exit(main())
