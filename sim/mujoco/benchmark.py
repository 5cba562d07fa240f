"""Throughput of the MuJoCo environment (the ``mujoco_env_steps_per_s`` figure of ``make bench``).

Beside the steps per second of each preset, the bare render loop of the same
scene (``mjr_render`` + ``mjr_readPixels`` and nothing else) is timed in the same
run: the limit of a step's render, and so the share of a step spent outside it.
"""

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


BARE_FRAMES = 300
"""Frames of each bare render loop."""


def bare_render_frames_per_s(frames: int = BARE_FRAMES, n_landmarks: int = 5) -> dict[str, float]:
    """Frames/s of bare render loops of the downward camera, where a benchmark episode's first step takes it.

    ``depth_seg``: the depth and segmentation pass as a step draws it (the
    sensor floor, :class:`~sim.mujoco.config.SceneConfig`); ``depth_seg_whole_ground``:
    the same pass over the whole ground; ``rgb``: the RGB pass (the RGB detector's).
    """
    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=n_landmarks, fidelity="ideal")
    try:
        env.reset(seed=BENCH_SEED)
        env.step(np.zeros(2))
        sensor, data = env.sensor, env.data
        res = sensor.camera.resolution
        step_option = sensor.floor_option if sensor.sees_sensor_floor_only(data) else sensor.option
        loops = {
            "depth_seg": (step_option, True),
            "depth_seg_whole_ground": (sensor.option, True),
            "rgb": (sensor.option, False),
        }
        return {
            name: round(
                1.0 / env.renderer.bare_render_seconds(data, sensor.camera_id, res, res, option, frames, seg), 1
            )
            for name, (option, seg) in loops.items()
        }
    finally:
        env.close()


def render_share(steps_per_s: dict[str, float], bare: dict[str, float]) -> dict[str, dict[str, float]]:
    """Per preset: a step's time over the bare render's (``step_over_render``) and the share outside it.

    The bare render of a preset is the depth and segmentation pass, plus the RGB
    pass for the RGB detector.
    """
    from sim.mujoco.fidelity import FidelityConfig

    out = {}
    for name, rate in steps_per_s.items():
        render = 1.0 / bare["depth_seg"]
        if FidelityConfig.preset(name).segmentation == "rgb_detector":
            render += 1.0 / bare["rgb"]
        step = 1.0 / rate
        out[name] = {"step_over_render": round(step / render, 2), "outside_render": round(1.0 - render / step, 3)}
    return out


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
    """Steps/s per fidelity preset with the bare render loop's frames/s, and ``processes`` env processes against one.

    The presets' steps/s, the bare render loops (:func:`bare_render_frames_per_s`,
    before and after them) and each preset's share of a step outside the render
    (:func:`render_share`); then ``realistic`` in ``processes`` processes. Every
    figure comes from this one call, so the speed-up compares against a
    baseline measured under the same load: the baseline is one worker process,
    set up exactly as each of the ``processes`` parallel ones (``spawn``, its
    own EGL context: a fork after a context deadlocks, one rendering thread).
    The load averages (``uptime``) are recorded before and after.
    """
    import multiprocessing as mp
    import os

    from sim.mujoco.fidelity import PRESETS

    out: dict = {"load_before": [round(x, 2) for x in os.getloadavg()]}
    # The bare render loops before and after the presets, so a change of load in between shows.
    before = bare_render_frames_per_s()
    rates = {name: round(benchmark_mujoco_env(steps, fidelity=name), 1) for name in PRESETS}
    after = bare_render_frames_per_s()
    out.update(rates)
    bare = {k: round((before[k] + after[k]) / 2.0, 1) for k in before}
    out["bare_render_frames_per_s"] = {**bare, "before": before, "after": after}
    out["render_share"] = render_share(rates, bare)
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
