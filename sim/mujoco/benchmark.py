"""Throughput of the MuJoCo environment (the ``mujoco_env_steps_per_s`` figure of ``make bench``)."""

from __future__ import annotations

import time

import numpy as np

BENCH_SEED = 0
"""Seed of the benchmark's episodes and random actions."""


def benchmark_mujoco_env(
    steps: int = 500, n_landmarks: int = 5, fidelity: str = "ideal", start_at: float | None = None
) -> float:
    """Environment steps per second with depth + segmentation at the default resolution.

    Random actions, resets included in the timing (as in training); the first
    episode warms up the renderer and is not timed.

    Args:
        steps: Timed environment steps (positive).
        n_landmarks: Landmarks per episode.
        fidelity: Sensor preset (sim.mujoco.fidelity.PRESETS).
        start_at: Wall-clock time (``time.time()``) to start the timed steps at,
            after the warm-up, so parallel processes time the same window.

    Returns:
        Steps per second.

    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=n_landmarks, fidelity=fidelity)
    rng = np.random.default_rng(BENCH_SEED)
    try:
        env.reset(seed=BENCH_SEED)
        done = False
        while not done:
            done = env.step(rng.uniform(-1, 1, 2))[2]
        env.reset()
        if start_at is not None:
            time.sleep(max(0.0, start_at - time.time()))
        start = time.perf_counter()
        for _ in range(steps):
            if env.step(rng.uniform(-1, 1, 2))[2]:
                env.reset()
        return steps / (time.perf_counter() - start)
    finally:
        env.close()


WORKER_START_S = 15.0
"""Seconds after the pool starts at which every worker begins its timed steps (start-up and warm-up fit in it)."""
_ONE_THREAD = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""Thread limits of a benchmark worker: one rasterizer thread (Mesa llvmpipe), one BLAS thread."""


def _worker(args: tuple[int, str, float]) -> float:
    """One benchmark process: one rendering thread (Mesa llvmpipe) and one OpenCV thread.

    llvmpipe otherwise starts a rasterizer thread per core, so one process
    already spreads over every core and a second one only competes with it;
    pinned to one thread each, processes add up. The variable must be set
    before the process creates its EGL context.
    """
    import os

    os.environ["LP_NUM_THREADS"] = "1"
    import cv2

    cv2.setNumThreads(1)
    return benchmark_mujoco_env(args[0], fidelity=args[1], start_at=args[2])


def benchmark_mujoco_presets(steps: int = 300, processes: int = 2) -> dict:
    """Steps/s per fidelity preset, and ``processes`` env processes against one (``realistic``).

    Every figure comes from this one call, so the speed-up compares against a
    baseline measured under the same load: the baseline is one worker process,
    set up exactly as each of the ``processes`` parallel ones (``spawn``, its
    own EGL context: a fork after a context deadlocks, one rendering thread).
    The load averages (``uptime``) are recorded before and after.
    """
    import multiprocessing as mp
    import os

    from sim.mujoco.fidelity import PRESETS

    out: dict = {"load_before": [round(x, 2) for x in os.getloadavg()]}
    out.update({name: round(benchmark_mujoco_env(steps, fidelity=name), 1) for name in PRESETS})
    ctx = mp.get_context("spawn")
    saved = {k: os.environ.get(k) for k in _ONE_THREAD}
    os.environ.update(_ONE_THREAD)  # inherited by the spawned workers before they import numpy
    try:
        # The baseline runs before and after the parallel run, so a change of load in between shows.
        # Every worker starts its timed steps at the same wall-clock time, after start-up and
        # warm-up, so the parallel ones really overlap (one that started late would otherwise
        # run alone and count a free core as a speed-up).
        singles = []

        def timed(n: int) -> list[float]:
            with ctx.Pool(n) as pool:
                return pool.map(_worker, [(steps, "realistic", time.time() + WORKER_START_S)] * n)

        singles.append(timed(1)[0])
        rates = timed(processes)
        singles.append(timed(1)[0])
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    single = float(np.mean(singles))
    out["realistic_one_process_one_thread"] = [round(x, 1) for x in singles]
    out["processes"] = processes
    out["realistic_aggregate"] = round(float(sum(rates)), 1)
    out["speedup"] = round(float(sum(rates)) / single, 3)
    out["load_after"] = [round(x, 2) for x in os.getloadavg()]
    return out
