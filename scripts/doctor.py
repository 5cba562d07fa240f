"""Which OpenGL backend works here for headless MuJoCo rendering, and how fast it renders.

The command line of :mod:`sim.mujoco.doctor`; ``--help`` lists the flags.
"""

import sys

from sim.mujoco.doctor import main

if __name__ == "__main__":
    sys.exit(main())
