"""The MuJoCo aerial simulator: scene authoring, off-screen rendering, the environment.

Importing this package selects the headless OpenGL backend (EGL, else OSMesa)
before MuJoCo is imported; see :mod:`sim.mujoco.gl`. The environment's throughput
benchmark is :func:`sim.mujoco.benchmark.benchmark_mujoco_env`.
"""

from sim import ENV_ID_MUJOCO
from sim.mujoco.gl import configure_backend

BACKEND = configure_backend()
"""The OpenGL backend MuJoCo renders with (``MUJOCO_GL``), None if none is installed."""


__all__ = ["BACKEND", "ENV_ID_MUJOCO"]
