"""The MuJoCo aerial simulator: scene authoring, off-screen rendering, the environment.

Importing this package selects the headless OpenGL backend (EGL, else OSMesa)
before MuJoCo is imported; see :mod:`sim.mujoco.gl`.
"""

from sim import ENV_ID_MUJOCO
from sim.mujoco.gl import configure_backend

BACKEND = configure_backend()
"""The OpenGL backend MuJoCo renders with (``MUJOCO_GL``), None if none is installed."""


def benchmark_mujoco_env(steps: int = 500) -> float:
    """Environment steps per second of ``LandmarkLocalizationMuJoCo-v0`` (5 landmarks, defaults).

    Imported lazily so ``import sim.mujoco`` stays cheap; see :mod:`sim.mujoco.benchmark`.
    """
    from sim.mujoco.benchmark import benchmark_mujoco_env as run

    return run(steps)


__all__ = ["BACKEND", "ENV_ID_MUJOCO", "benchmark_mujoco_env"]
