"""Calibrate the measurement variance of the back-projected centre from the renderer.

Renders every library object at random positions and headings in the view,
adds depth noise of several strengths, runs the detection, and fits
:class:`perception.measurement_model.MeasurementModel` to the squared centre errors.
The fitted coefficients are committed as ``CALIBRATED_MEASUREMENT`` in
``sim/mujoco/config.py``; re-run after changing the camera or the library:

    python -m sim.mujoco.variance_calibration --poses 150 --out outputs/calibration.json
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

# sim.mujoco (imported first, as this module's package) selects the OpenGL backend before mujoco loads.
from sim.mujoco import BACKEND  # isort: split

import mujoco
import numpy as np

from perception.camera import CameraPose, intrinsics_from_fovy
from perception.detection import DetectionConfig, detect_landmarks
from perception.measurement_model import MeasurementModel, fit_measurement_model
from perception.noise import DepthNoise, add_depth_noise
from sim.io import atomic_write_json
from sim.mujoco import assets as A
from sim.mujoco.config import SceneConfig
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import build_scene, compile_spec, library_objects

NOISE_LEVELS: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1)
"""Depth noise stds sampled, metres."""
NOISE_DRAWS = 3
"""Noise draws per pose and noise level."""
CALIBRATION_SEED = 11


def collect_samples(
    poses_per_object: int,
    config: SceneConfig | None = None,
    noise_levels: Sequence[float] = NOISE_LEVELS,
    detection: DetectionConfig | None = None,
    seed: int = CALIBRATION_SEED,
) -> dict[str, np.ndarray]:
    """Render, perturb and detect; returns arrays ``pixels``, ``noise_std``, ``sq_error``, ``object``."""
    config = config or SceneConfig()
    res, half = config.camera.resolution, config.camera.footprint_half_side
    rng = np.random.default_rng(seed)
    intr = intrinsics_from_fovy(config.camera.fovy_deg, res, res)
    out: dict[str, list] = {"pixels": [], "noise_std": [], "sq_error": [], "object": []}
    for k, obj in enumerate(library_objects()):
        model = compile_spec(build_scene([obj], np.zeros((1, 2)), config))
        data = mujoco.MjData(model)
        labels = np.full(model.ngeom, -1, dtype=np.int32)
        labels[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, A.landmark_geom(0))] = 0
        cid = camera_id(model, A.DOWN_CAMERA)
        option = groups_option(A.DOWN_CAMERA_GROUPS)
        mocap = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, A.landmark_body(0))])
        with OffscreenRenderer(model, res, res) as renderer:
            for _ in range(poses_per_object):
                xy = rng.uniform(-half, half, 2)
                yaw = rng.uniform(0, 2 * np.pi)
                data.mocap_pos[mocap] = [xy[0], xy[1], 0.0]
                data.mocap_quat[mocap] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
                mujoco.mj_forward(model, data)
                depth, seg = renderer.depth_and_segmentation(data, cid, res, res, option, labels)
                pose = CameraPose.from_opengl(data.cam_xpos[cid], data.cam_xmat[cid])
                for std in noise_levels:
                    for _ in range(NOISE_DRAWS if std > 0 else 1):
                        eps = rng.standard_normal(depth.shape).astype(np.float32)
                        noisy = add_depth_noise(depth, eps, DepthNoise(std=std))
                        det = detect_landmarks(noisy, seg, intr, pose, 1, detection)
                        if det.detected[0]:
                            out["pixels"].append(det.pixels[0])
                            out["noise_std"].append(std)
                            out["sq_error"].append(float(np.mean((det.centres[0] - xy) ** 2)))
                            out["object"].append(k)
    return {key: np.asarray(v) for key, v in out.items()}


def calibrate(poses_per_object: int, config: SceneConfig | None = None) -> tuple[MeasurementModel, dict]:
    """Collect samples and fit; returns the model and a summary of the samples."""
    samples = collect_samples(poses_per_object, config)
    fit = fit_measurement_model(samples["pixels"], samples["noise_std"], samples["sq_error"])
    rmse = {
        f"{std:g}": round(float(np.sqrt(samples["sq_error"][samples["noise_std"] == std].mean())), 5)
        for std in NOISE_LEVELS
    }
    summary = {"samples": int(len(samples["pixels"])), "rmse_per_axis_by_noise": rmse, "backend": BACKEND}
    return fit, summary


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--poses", type=int, default=150, help="poses per library object")
    parser.add_argument("--out", type=Path, default=None, help="write the fit and summary as JSON")
    args = parser.parse_args(argv)
    fit, summary = calibrate(args.poses)
    doc = {"model": asdict(fit), **summary}
    print(json.dumps(doc, indent=2))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
