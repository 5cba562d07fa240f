"""Calibrate the 2-D twin of a MuJoCo fidelity preset against the renderer (docs/METHOD.md §7).

Flies the committed ``ppo-att-square`` policies in ``LandmarkLocalizationMuJoCo-v0``
at the preset over random layouts that are never test episodes (episode seeds
``CALIBRATION_EPISODE_SEED + i``, layouts drawn by the env itself), and records for
every step and landmark: where its true centre lies relative to the true camera
footprint (the signed distance d), whether the chain detected it, the image error of
the detection (centre minus truth minus the shift that back-projection at the
estimated pose gives, :func:`perception.pose.ground_shift`) and the image V the chain
reported. Per library object and bin of d it fits the detection probability, the
image error variance and the mean reported information, each shrunk towards the
value pooled over objects where an object has few samples. Writes the calibration
the twin loads (:class:`sim.sensor_model.TwinCalibration`):

    python -m policies.experiments.twin_calibration --fidelity realistic   # -> assets/twin/realistic.json
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import sim.mujoco  # noqa: F401  (selects the OpenGL backend before anything imports mujoco)
from perception.pose import ground_shift
from policies.checkpoints import SEEDS, family_paths, load_policy
from policies.episodes import PRETRAINED_DIR
from policies.experiments import cli
from policies.rollouts import model_actor
from policies.run import git_commit
from sim.fov import body_frame, sdf_square
from sim.io import atomic_write_json
from sim.landmark_env import make_task, observation_space
from sim.mujoco.assets import REPO_ROOT
from sim.mujoco.config import SceneConfig
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.fidelity import FidelityConfig, own_pose
from sim.mujoco.scene import library_objects
from sim.sensor_model import TWIN_PRESETS, TwinCalibration, calibration_path, fingerprint

CALIBRATION_EPISODE_SEED = 500_000
"""Offset of the held-out episode seeds (the test episodes use policies.episodes.EVAL_SEED + i)."""
COUNTS: tuple[int, ...] = (3, 5, 8)
"""Landmark counts flown (each with its preset horizon and bound)."""
EPISODES = 60
"""Episodes per landmark count."""
EDGES = tuple(np.round(np.arange(-2.0, 1.0001, 0.1), 3).tolist())
"""Bin edges of the signed distance to the footprint, metres: the centre (−2) to beyond any object's reach."""
SHRINK_SAMPLES = 5.0
"""Pseudo-samples of the pooled value in each object's bin estimate (shrinkage towards the pool)."""
MODEL = "ppo-att-square"
"""The policy family flown (the transferred policy, so the views are the test's)."""


@dataclass
class Samples:
    """Per (step, landmark) records: object slot, signed distance, detected, squared error, reported V."""

    obj: list[np.ndarray]
    d: list[np.ndarray]
    detected: list[np.ndarray]
    sq_error: list[np.ndarray]
    info: list[np.ndarray]

    @classmethod
    def empty(cls) -> Samples:
        return cls([], [], [], [], [])

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(np.concatenate(x) for x in (self.obj, self.d, self.detected, self.sq_error, self.info))


def transfer_task(n: int):
    """The task of ``n`` landmarks with the camera footprint as its FoV."""
    return make_task(n, fov_shape="square", fov_size=SceneConfig().camera.footprint_half_side)


def collect(preset: str, counts: Sequence[int], episodes: int, models: Path, progress: bool = True) -> Samples:
    """Fly the policies at ``preset`` and record every (step, landmark) sample."""
    out = Samples.empty()
    rigid = FidelityConfig.preset(preset).mount.mount == "rigid"
    for n in counts:
        task = transfer_task(n)
        actors = [model_actor(load_policy(p, observation_space(task))) for p in family_paths(models, "", n, SEEDS)]
        env = LandmarkLocalizationMuJoCoEnv(task=task, fidelity=preset)
        half = task.sensor.fov_size
        try:
            for i in range(episodes):
                actor = actors[i % len(actors)]
                obs, _ = env.reset(seed=CALIBRATION_EPISODE_SEED + 1000 * n + i)
                done = False
                while not done:
                    obs, _, terminated, truncated, info = env.step(actor(np.asarray(obs)[None])[0])
                    done = terminated or truncated
                    y, x = env.landmarks, env.agent
                    reading = env.last_reading
                    det = reading.detection
                    white = reading.image_variance
                    camera = env.data.cam_xpos[env.sensor.camera_id]
                    shift = ground_shift(y - camera[:2], float(camera[2]), env.pose_error, rigid)
                    err = np.where(det.detected[:, None], det.centres - y - shift, 0.0)
                    out.obj.append(np.arange(n))
                    out.d.append(sdf_square(body_frame(x, y), half))
                    out.detected.append(det.detected.copy())
                    out.sq_error.append((err**2).mean(axis=1))
                    out.info.append(np.where(det.detected, 1.0 / np.where(det.detected, white, 1.0), 0.0))
                if progress:
                    print(f"\r{preset}: n={n} episode {i + 1}/{episodes}", end="", file=sys.stderr, flush=True)
        finally:
            env.close()
        if progress:
            print(file=sys.stderr)
    return out


def shrunk(total: np.ndarray, count: np.ndarray, pooled: np.ndarray) -> np.ndarray:
    """Per-object bin means (K, B) shrunk towards the pooled means (B,) by :data:`SHRINK_SAMPLES`."""
    return (total + SHRINK_SAMPLES * pooled) / (count + SHRINK_SAMPLES)


def fit(samples: Samples, n_objects: int, edges: Sequence[float] = EDGES) -> dict[str, np.ndarray]:
    """Detection probability, image error variance and image V per object and bin of d."""
    obj, d, detected, sq, info = samples.arrays()
    obj = obj % n_objects
    edges = np.asarray(edges, dtype=float)
    nb = len(edges) - 1
    b = np.clip(np.searchsorted(edges, d, side="right") - 1, 0, nb - 1)
    inside = d < edges[-1]
    obj, b, detected, sq, info = obj[inside], b[inside], detected[inside], sq[inside], info[inside]

    def table(values: np.ndarray, where: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        total, count = np.zeros((n_objects, nb)), np.zeros((n_objects, nb))
        np.add.at(total, (obj[where], b[where]), values[where])
        np.add.at(count, (obj[where], b[where]), 1.0)
        return total, count

    every = np.ones_like(detected)
    hits, seen = table(detected.astype(float), every)
    pooled_rate = (hits.sum(0) + 0.5) / (seen.sum(0) + 1.0)
    err_total, err_count = table(sq, detected)
    info_total, _ = table(info, detected)
    overall_err = err_total.sum() / max(err_count.sum(), 1.0)
    overall_info = info_total.sum() / max(err_count.sum(), 1.0)
    pooled_count = err_count.sum(0)
    pooled_err = np.where(pooled_count > 0, err_total.sum(0) / np.maximum(pooled_count, 1.0), overall_err)
    pooled_info = np.where(pooled_count > 0, info_total.sum(0) / np.maximum(pooled_count, 1.0), overall_info)
    return {
        "detect": shrunk(hits, seen, pooled_rate),
        "error_var": shrunk(err_total, err_count, pooled_err),
        "image_var": 1.0 / shrunk(info_total, err_count, pooled_info),
        "samples": seen,
        "detections": err_count,
        "beyond_edges_detected": int(samples.arrays()[2][~inside].sum()),
    }


def calibrate(preset: str, counts: Sequence[int], episodes: int, models: Path, command: str) -> TwinCalibration:
    """Collect and fit the twin of ``preset`` (see the module docstring)."""
    scene = SceneConfig()
    fidelity = FidelityConfig.preset(preset)
    objects = tuple(o.name for o in library_objects())  # the env's assignment: landmark j shows objects[j % K]
    commit = git_commit()  # the code that collects, read before the long run
    samples = collect(preset, counts, episodes, models)
    table = fit(samples, len(objects))
    return TwinCalibration(
        preset=preset,
        edges=np.asarray(EDGES, dtype=float),
        objects=objects,
        detect=table["detect"],
        error_var=table["error_var"],
        image_var=table["image_var"],
        pose_variance=float(fidelity.pose_variance(scene.camera.altitude)),
        footprint_half_side=scene.camera.footprint_half_side,
        pose=own_pose(fidelity, scene.camera.altitude),
        scene=scene_signature(preset),
        source={
            "command": command,
            "commit": commit,
            "model": shown_path(models),
            "counts": list(counts),
            "episodes_per_count": episodes,
            "episode_seed": CALIBRATION_EPISODE_SEED,
            "samples": int(table["samples"].sum()),
            "detections": int(table["detections"].sum()),
            "detections_beyond_edges": table["beyond_edges_detected"],
        },
    )


def shown_path(path: Path) -> str:
    """``path`` relative to the repository where it lies inside it (a calibration names no machine's folders)."""
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def scene_signature(preset: str) -> dict:
    """What a calibration must match: the camera, the landmark objects and the preset's settings."""
    cam = SceneConfig().camera
    return {
        "altitude": cam.altitude,
        "footprint_half_side": cam.footprint_half_side,
        "resolution": cam.resolution,
        "fidelity": fingerprint(FidelityConfig.preset(preset)),
    }


def check_matches(calibration: TwinCalibration, preset: str) -> None:
    """Refuse a twin calibration made for another preset, camera or preset setting.

    Raises:
        ValueError: Naming what differs and the command that remakes the calibration.

    """
    expected = scene_signature(preset)
    found = {k: calibration.scene.get(k) for k in expected}
    if calibration.preset != preset or found != expected:
        differs = [k for k in expected if found[k] != expected[k]] or ["preset"]
        raise ValueError(
            f"the twin calibration of {calibration.preset!r} does not match the MuJoCo preset {preset!r} "
            f"(differs in {', '.join(differs)}); remake it with "
            f"`python -m policies.experiments.twin_calibration --fidelity {preset}`"
        )


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    p = cli.Parser(prog="twin_calibration", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--fidelity", choices=TWIN_PRESETS, nargs="+", required=True, help="presets to calibrate")
    p.add_argument("--episodes", type=cli.positive_int, default=EPISODES, help="episodes per landmark count")
    p.add_argument("--models", type=Path, default=PRETRAINED_DIR / MODEL, help="folder with n<N>/seed<S>/")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: the committed assets/twin/)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Calibrate each preset and write ``<out>/<preset>.json``; exit 0, or 2 with one line."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    command = "python -m policies.experiments.twin_calibration " + " ".join(argv if argv is not None else sys.argv[1:])
    for preset in args.fidelity:
        cal = calibrate(preset, COUNTS, args.episodes, args.models, command)
        path = calibration_path(preset) if args.out is None else args.out / f"{preset}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(path, cal.to_json())
        rate = cal.source["detections"] / max(cal.source["samples"], 1)
        print(f"{preset}: {cal.source['samples']} samples, {cal.source['detections']} detections "
              f"({rate:.3f} of samples within reach) -> {path}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
