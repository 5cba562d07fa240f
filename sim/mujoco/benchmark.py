"""Throughput of the MuJoCo environment (the ``mujoco_env_steps_per_s`` figure of ``make bench``)."""

from __future__ import annotations

import time

import numpy as np

BENCH_SEED = 0
"""Seed of the benchmark's episodes and random actions."""


def benchmark_mujoco_env(steps: int = 500, n_landmarks: int = 5) -> float:
    """Environment steps per second with depth + segmentation at the default resolution.

    Random actions, resets included in the timing (as in training); the first
    episode warms up the renderer and is not timed.

    Args:
        steps: Timed environment steps (positive).
        n_landmarks: Landmarks per episode.

    Returns:
        Steps per second.

    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=n_landmarks)
    rng = np.random.default_rng(BENCH_SEED)
    try:
        env.reset(seed=BENCH_SEED)
        done = False
        while not done:
            done = env.step(rng.uniform(-1, 1, 2))[2]
        env.reset()
        start = time.perf_counter()
        for _ in range(steps):
            if env.step(rng.uniform(-1, 1, 2))[2]:
                env.reset()
        return steps / (time.perf_counter() - start)
    finally:
        env.close()
