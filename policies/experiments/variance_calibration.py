"""Calibrate the measurement variance of the back-projected centre from the renderer.

Renders every library object at random positions and headings in the view,
adds depth noise of several strengths, runs the detection, and fits
:class:`perception.measurement_model.MeasurementModel` to the squared centre errors.
The fitted coefficients are committed as ``CALIBRATED_MEASUREMENT`` in
``sim/mujoco/config.py``; re-run after changing the camera or the library:

    python -m policies.experiments.variance_calibration --poses 150 --out outputs/calibration.json

A fidelity preset's chain (docs/METHOD.md §7) is calibrated on the views the
transfer test flies (:func:`calibrate_preset`):

    python -m policies.experiments.variance_calibration --fidelity realistic

and so is a catalog of your own (``--objects``, as the MuJoCo commands take it): the
result's ``shared_by_object`` holds each object's shared part under its name, and
``LandmarkLocalizationMuJoCoEnv(objects=..., calibration=FILE)`` applies it
(:func:`sim.mujoco.catalog.apply_calibration`):

    python -m policies.experiments.variance_calibration --fidelity realistic --objects DIR --out cal.json
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

# sim.mujoco (imported first, as this module's package) selects the OpenGL backend before mujoco loads.
from sim.mujoco import BACKEND  # isort: split

import mujoco
import numpy as np
from scipy.optimize import brentq

from perception.camera import CameraPose, intrinsics_from_fovy
from perception.detection import DetectionConfig, detect_landmarks
from perception.measurement_model import MeasurementModel, fit_measurement_model
from perception.noise import DepthNoise, add_depth_noise
from perception.pose import PERFECT_POSE, ground_shift
from policies.checkpoints import SEEDS, load_family
from policies.episodes import EPISODES_FILE, PRETRAINED_DIR, load_episode_file
from policies.rollouts import model_actor
from sim.io import atomic_write_json
from sim.landmark_env import make_task, observation_space
from sim.mujoco import assets
from sim.mujoco.catalog import expand_catalog, resolve_objects
from sim.mujoco.config import SceneConfig
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.fidelity import FidelityConfig
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import build_scene, compile_spec, library_objects

NOISE_LEVELS: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1)
"""Depth noise stds sampled, metres."""
NOISE_DRAWS = 3
"""Noise draws per pose and noise level."""
CALIBRATION_SEED = 11
CALIBRATION_EPISODE_SEED = 500_000
"""Offset of the held-out episode seeds of the preset calibration (the test uses policies.episodes.EVAL_SEED + i)."""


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
        labels[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, assets.landmark_geom(0))] = 0
        cid = camera_id(model, assets.DOWN_CAMERA)
        option = groups_option(assets.DOWN_CAMERA_GROUPS)
        mocap = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, assets.landmark_body(0))])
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
    parser.add_argument(
        "--fidelity", default=None, help="calibrate a fidelity preset's chain instead (ideal, realistic, harsh)"
    )
    parser.add_argument(
        "--objects", nargs="+", default=None, help="with --fidelity: the catalog to calibrate (default: the library)"
    )
    parser.add_argument("--episodes", type=int, default=CALIBRATION_EPISODES, help="with --fidelity: held-out episodes")
    parser.add_argument(
        "--own-pose", action="store_true",
        help="with --fidelity: fly with the preset's navigation error, errors net of its known ground shift "
        "(the image part as the evaluation posterior judges it)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.objects is not None and not args.fidelity:
        parser.error("--objects calibrates a preset's chain: give --fidelity too")
    if args.fidelity:
        objects = None
        if args.objects is not None:
            try:
                objects = [str(e) for e in expand_catalog(args.objects)]
                resolve_objects(objects)
            except ValueError as exc:
                parser.error(str(exc))
        doc = calibrate_preset(args.fidelity, args.episodes, objects, args.own_pose)
    else:
        fit, summary = calibrate(args.poses)
        doc = {"model": asdict(fit), **summary}
    print(json.dumps(doc, indent=2))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.out, doc)
    return 0


GROSS_ERROR = 0.25
"""Centre error beyond which a calibration sample is a gross error, metres (6× the truncated RMSE)."""
CALIBRATION_EPISODES = 150
"""Held-out episodes of a preset calibration."""
MIN_OBJECT_SAMPLES = 30
"""Fewest truncated detections of an object for a truncation term of its own (else the pooled one)."""


def collect_preset_samples(
    fidelity,
    n_landmarks: int = 5,
    episodes: int = CALIBRATION_EPISODES,
    objects: Sequence[str] | None = None,
    own_pose: bool = False,
) -> dict[str, np.ndarray]:
    """Detections of a preset's chain, on held-out layouts of the committed 5-landmark test configuration.

    The committed ``ppo-att-square`` policy flies (so the views are the kind
    the test sees) on held-out random layouts (seeds CALIBRATION_EPISODE_SEED + i,
    never the test episodes, whose seeds are policies.episodes.EVAL_SEED + i).
    By default the pose is perfect and the gimbal exact, so the errors are the
    image part of V alone (the pose part is analytic). With ``own_pose`` the
    drone flies with the preset's navigation error and each error is taken net
    of the shift that error puts on the ground point (:func:`perception.pose.ground_shift`,
    as the image posterior removes it): the image part as the posterior judges it,
    with what the first-order shift leaves over (a point on an object's top is
    nearer than the ground) and the detector's association under the bias. Either
    way, detections made of another object's pixels are left out (they are counted
    as false associations, not as image error). Returns per detection ``pixels``,
    ``truncated``, ``error`` (2,), ``group`` (episode·n + landmark) and
    ``reach_var``. ``objects`` is the catalog the landmarks show (default: the library).
    """
    cfg = fidelity
    if not own_pose:
        cfg = replace(fidelity, pose=PERFECT_POSE, mount=replace(fidelity.mount, residual_std=0.0))
    es = load_episode_file(EPISODES_FILE)[n_landmarks]  # for the horizon and bound only
    task = make_task(n_landmarks, horizon=es.horizon, bound=es.bound, fov_shape="square", fov_size=2.0)
    models = load_family(PRETRAINED_DIR / "ppo-att-square", "", n_landmarks, list(SEEDS), observation_space(task))
    actor = model_actor(models[0])
    env = LandmarkLocalizationMuJoCoEnv(task=task, fidelity=cfg, **({"objects": list(objects)} if objects else {}))
    out: dict[str, list] = {"pixels": [], "truncated": [], "error": [], "group": [], "reach_var": [], "object": []}
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=CALIBRATION_EPISODE_SEED + i)
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(actor(np.asarray(obs)[None])[0])
                done = terminated or truncated
                det = env._last_reading.detection
                truth = env.landmarks
                if own_pose:
                    camera = env.data.cam_xpos[env.sensor.camera_id]
                    rigid = cfg.mount.mount == "rigid"
                    truth = truth + ground_shift(truth - camera[:2], float(camera[2]), env.pose_error, rigid)
                for j in np.flatnonzero(det.detected & ~env._last_reading.false_association):
                    out["pixels"].append(det.pixels[j])
                    out["truncated"].append(det.truncated[j])
                    out["error"].append(det.centres[j] - truth[j])
                    out["group"].append(i * n_landmarks + j)
                    out["object"].append(env._objects[j % len(env._objects)].name)
                    out["reach_var"].append(getattr(env.sensor, "reach_var", np.zeros(n_landmarks))[j])
    finally:
        env.close()
    return {key: np.asarray(v) for key, v in out.items()}


def truncation_term(sq_error: np.ndarray, base_var: np.ndarray) -> float:
    """The variance t ≥ 0 that, added to each truncated detection's ``base_var``, gives mean(sq / V) = 1.

    The NEES averages each squared error over its own V, so the term is fitted on that
    scale: matching the mean squared error instead (t = mean(sq − base)) leaves the
    normalized errors of the truncated detections, whose base V varies tenfold with the
    pixel count and the reach, about 1.3 on average (Jensen).
    """
    sq_error, base_var = np.asarray(sq_error, dtype=float), np.asarray(base_var, dtype=float)

    def excess(t: float) -> float:
        return float(np.mean(sq_error / (base_var + t))) - 1.0

    if excess(0.0) <= 0.0:
        return 0.0
    high = float(np.max(sq_error))
    return float(brentq(excess, 0.0, high))


def calibrate_preset(
    name: str, episodes: int = CALIBRATION_EPISODES, objects: Sequence[str] | None = None, own_pose: bool = False
) -> dict:
    """Fit a preset's image V: floor + c/k on full detections, the truncation term, the shared part.

    The truncation term is :func:`truncation_term`, pooled and per object. The shared part is, per
    landmark seen at least twice in an episode, its squared mean error less the
    mean's own noise (per axis), averaged with one
    weight per landmark as the NEES test weighs them; gross errors (> GROSS_ERROR:
    a wrong association or merged blobs, which the evaluation posterior's gate
    rejects) are left out of every fit and counted.
    """
    fidelity = FidelityConfig.preset(name)
    s = collect_preset_samples(fidelity, episodes=episodes, objects=objects, own_pose=own_pose)
    sq = np.mean(s["error"] ** 2, axis=1)
    ok = np.sqrt(2 * sq) < GROSS_ERROR
    full = ok & ~s["truncated"]
    fit = fit_measurement_model(s["pixels"][full], np.zeros(full.sum()), sq[full])
    trunc = ok & s["truncated"]
    model_var = fit.variance(s["pixels"], 0.0)
    base = model_var + s["reach_var"]
    extra = truncation_term(sq[trunc], base[trunc]) if trunc.any() else 0.0
    # Per object where it was cut often enough to fit its own: a tall object cut by the border shows its side.
    truncated_by_object = {
        str(obj): round(truncation_term(sq[trunc & (s["object"] == obj)], base[trunc & (s["object"] == obj)]), 8)
        for obj in sorted(set(s["object"][trunc].tolist()))
        if np.sum(trunc & (s["object"] == obj)) >= MIN_OBJECT_SAMPLES
    }
    products: dict[str, list[float]] = {}
    for g in np.unique(s["group"][ok]):
        e = s["error"][ok & (s["group"] == g)]
        if len(e) >= 2:  # squared group mean less its own noise: the shared variance, one value per landmark
            obj = s["object"][ok & (s["group"] == g)][0]
            products.setdefault(obj, []).append(float(np.mean(e.mean(axis=0) ** 2 - e.var(axis=0, ddof=1) / len(e))))
    by_object = {k: round(max(float(np.mean(v)), 0.0), 8) for k, v in sorted(products.items())}
    shared = float(np.mean([x for v in products.values() for x in v])) if products else 0.0
    return {
        "preset": name,
        "own_pose": own_pose,
        "objects": list(objects) if objects else list(assets.LANDMARK_LIBRARY),
        "floor": fit.floor,
        "pixel_coef": fit.pixel_coef,
        "truncated_variance": max(extra, 0.0),
        "truncated_by_object": truncated_by_object,
        "shared_variance": max(shared, 0.0),
        "shared_by_object": by_object,
        "samples": int(ok.sum()),
        "truncated_samples": int(trunc.sum()),
        "gross_errors": int((~ok).sum()),
        "rmse_full": float(np.sqrt(sq[full].mean())) if full.any() else None,
        "rmse_truncated": float(np.sqrt(sq[trunc].mean())) if trunc.any() else None,
    }


if __name__ == "__main__":
    raise SystemExit(main())
