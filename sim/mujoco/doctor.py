"""Check the headless rendering setup: which OpenGL backend works, and how fast it renders.

Probes EGL and OSMesa in fresh subprocesses (a process can only ever use one),
then times RGB, depth and segmentation frames at 64, 128 and 256 pixels with
the backend this process uses, and one environment step. Exit status 1 if no
backend works.

    python scripts/doctor.py [--frames 200] [--json out.json]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from sim.io import atomic_write_json

SIZES = (64, 128, 256)
"""Square image sizes timed, pixels."""
PROBE_TIMEOUT_S = 60
"""Seconds a backend probe may take."""
PROBE = """
import numpy as np
import sim.mujoco
from sim.mujoco.scene import build_scene, compile_spec, library_objects
from sim.mujoco.render import OffscreenRenderer, groups_option
import mujoco
m = compile_spec(build_scene(library_objects()[:1], np.zeros((1, 2))))
d = mujoco.MjData(m); mujoco.mj_forward(m, d)
with OffscreenRenderer(m, 32, 32) as r:
    img = r.rgb(d, 0, 32, 32, groups_option((0, 2)))
print("ok", sim.mujoco.BACKEND, img.shape)
"""


def probe(backend: str) -> tuple[bool, str]:
    """Try rendering one frame with ``backend`` in a subprocess; (works, last line of output)."""
    env = {**os.environ, "MUJOCO_GL": backend}
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        run = subprocess.run(
            [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=PROBE_TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        return False, f"timed out after {PROBE_TIMEOUT_S} s"
    lines = (run.stdout + run.stderr).strip().splitlines() or ["(no output)"]
    return run.returncode == 0 and lines[-1].startswith("ok"), lines[-1]


def fps(fn, frames: int) -> float:
    """Calls of ``fn`` per second over ``frames`` calls (after one warm-up call)."""
    fn()
    start = time.perf_counter()
    for _ in range(frames):
        fn()
    return frames / (time.perf_counter() - start)


def timings(frames: int) -> dict:
    """Render rates (RGB, depth, segmentation) at 64, 128 and 256 px, frames/s."""
    import mujoco
    import numpy as np

    from sim.mujoco import assets
    from sim.mujoco.benchmark import benchmark_mujoco_env
    from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
    from sim.mujoco.scene import build_scene, compile_spec, library_objects

    objects = library_objects()
    positions = np.array([[-1.0, 1.0], [0.0, 1.0], [1.0, 1.0], [-1.0, -1.0], [0.0, -1.0], [1.0, -1.0]])
    model = compile_spec(build_scene(objects, positions))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    labels = np.arange(model.ngeom, dtype=np.int32)
    cam = camera_id(model, assets.DOWN_CAMERA)
    opt = groups_option(assets.DOWN_CAMERA_GROUPS)
    table = {}
    with OffscreenRenderer(model, max(SIZES), max(SIZES)) as r:
        for s in SIZES:
            table[s] = {
                "rgb": fps(lambda s=s: r.rgb(data, cam, s, s, opt), frames),
                "depth": fps(lambda s=s: r.depth(data, cam, s, s, opt), frames),
                "segmentation": fps(lambda s=s: r.depth_and_segmentation(data, cam, s, s, opt, labels)[1], frames),
            }
    return {"fps": table, "mujoco_env_steps_per_s": benchmark_mujoco_env(max(100, frames))}


def main(argv: list[str] | None = None) -> int:
    """Probe the backends, time rendering, print (and optionally write) the report."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=200, help="frames timed per measurement")
    parser.add_argument("--json", type=Path, default=None, help="also write the report as JSON")
    args = parser.parse_args(argv)
    user_choice = os.environ.get("MUJOCO_GL")
    import sim.mujoco
    from sim.mujoco.gl import SYSTEM_PACKAGES, library_available, missing_backend_message

    report: dict = {"MUJOCO_GL": user_choice, "selected": sim.mujoco.BACKEND, "backends": {}}
    print(f"MUJOCO_GL={report['MUJOCO_GL']!r}; this process renders with {sim.mujoco.BACKEND!r}")
    for backend in ("egl", "osmesa"):
        works, detail = probe(backend)
        report["backends"][backend] = {"library_found": library_available(backend), "works": works, "detail": detail}
        verdict = "works" if works else f"FAILS ({detail}); install {SYSTEM_PACKAGES[backend]}"
        print(f"  {backend:7s} library {'found' if library_available(backend) else 'missing':7s} {verdict}")
    if not any(b["works"] for b in report["backends"].values()):
        print(missing_backend_message(), file=sys.stderr)
        return 1
    if not report["backends"].get(sim.mujoco.BACKEND or "", {}).get("works", False):
        print(f"the selected backend {sim.mujoco.BACKEND!r} fails; set MUJOCO_GL to one that works", file=sys.stderr)
        return 1
    report.update(timings(args.frames))
    print("frames per second (downward camera, six landmarks, shadows off):")
    print(f"  {'size':>5s} {'rgb':>8s} {'depth':>8s} {'seg':>8s}")
    for size, row in report["fps"].items():
        print(f"  {size:5d} {row['rgb']:8.0f} {row['depth']:8.0f} {row['segmentation']:8.0f}")
    print(
        f"MuJoCo env (depth + segmentation in one pass, default resolution): "
        f"{report['mujoco_env_steps_per_s']:.0f} steps/s"
    )
    if args.json:
        atomic_write_json(args.json, report)
    return 0
