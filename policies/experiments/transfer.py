"""Sim-to-sim transfer: the same PPO-att policy on the same episodes in 2-D and in MuJoCo.

The 2-D side uses the square FoV of the MuJoCo camera footprint (half-side
2 m), so the only difference between the two columns is the sensor: analytic
measurements with σ = 0.5 m in 2-D, rendered depth + segmentation and
back-projection in MuJoCo (docs/METHOD.md §7). Episode i runs with seed
EVAL_SEED + i on both sides (same initial estimates), and model i of the three
seeds runs its share of the episodes (docs/METHOD.md §6); both sides run through
:func:`policies.rollouts.run_episode`. Writes to DIR:

    results.json          {"results": [{"env": "2d" | "mujoco", "landmarks", "reward_mean", ...}], "gap": [...]}
    transfer.md           table with the gap and whether the transfer criteria are met
    world.json            the world flags (--objects, --distractors, --scene ...) where any is given
                          (results.json is the same file as without them when they describe the library world)
    trajectories_n{N}[_<preset>].png  2-D (top) and MuJoCo (bottom) trajectories of the first episodes
    episode_n{N}.mp4      composite video of the first MuJoCo episode (realistic where it runs: the chase
                          view shows the body's tilt)

    python scripts/transfer_eval.py --landmarks 5 --out outputs/transfer

Each episode is independent (the envs are reset with its seed and layout), so the work
splits into :class:`EpisodeShard` s of at most ``--chunk-episodes`` episodes of one seed
model, each with its own 2-D and MuJoCo env (and so its own GL context), and one
:class:`VideoShard` per configuration that renders the video and returns its bytes.
:func:`plan_shards`, :func:`run_shard` and :func:`merge` are the whole run, serial or
(``--workers N``) on Ray, with the same ``results.json``; the process that plans and
merges renders nothing.

Why one module: the 2-D, twin and MuJoCo columns of one episode run in one shard, and
its plan, run, merge and report steps share the shard types and result records.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import sim.mujoco  # noqa: F401  (selects the OpenGL backend before anything imports mujoco)
from policies.checkpoints import SEEDS, MissingCheckpointError, family_paths, load_family, load_policy
from policies.episodes import (
    EPISODES_FILE,
    PRETRAINED_DIR,
    EpisodeSet,
    check_episodes,
    episode_seeds,
    load_episode_file,
    protocol_chunks,
    select_configurations,
)
from policies.experiments import cli
from policies.experiments.twin_calibration import check_matches
from policies.experiments.world import add_world_flags, scene_counts, scene_episodes, world_kwargs
from policies.planners import make_planner
from policies.rollouts import Actor, EpisodeResult, inference_threads, model_actor, run_episode
from policies.run import file_digest
from sim.config import TaskConfig
from sim.io import atomic_write, atomic_write_bytes, atomic_write_json, atomic_write_text, save_figure
from sim.landmark_env import LandmarkLocalization2DEnv, make_task, observation_space
from sim.markdown import Column, cell, key_columns, markdown_table
from sim.mujoco.config import SceneConfig
from sim.mujoco.consistency import nees_interval
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.fidelity import PRESETS, FidelityConfig, with_depth_noise
from sim.sensor_model import TWIN_PRESETS, load_calibration

DEFAULT_MODEL = "ppo-att-square"
"""PPO-att trained in 2-D with the square FoV of the camera footprint."""
TWIN_TOLERANCE = 0.10
"""The twin predicts MuJoCo when its detections, sensed information and MAE are each within ±10 %."""
ENVS = ("2d", "twin", "mujoco")
"""The sides of the comparison: the paper's 2-D sensor, the calibrated 2-D twin of a preset, MuJoCo."""
PLANNER_METHODS = ("oracle", "icr", "greedy", "random")
"""Planning baselines that run in every env through the actor interface (``policies.planners``)."""
RANKED_BASELINES = ("greedy", "icr", "random")
"""Methods the policy must beat in MuJoCo for Table I's ranking to survive."""

"""Methods the policy must beat in MuJoCo for Table I's ranking to survive."""
VIDEO_FPS = 20
"""Frames per second of the videos (substep frames make the motion smooth)."""
FIGURE_COLUMNS = 3
"""Episodes shown per trajectory figure."""
CHUNK_EPISODES = 5
"""Default episodes per shard: a few MuJoCo episodes pay for building a shard's envs, and
30 episodes make 6 shards per configuration to spread over workers."""
TRAIN_HINT = (
    "train square-FoV PPO-att models with `python scripts/train.py --model ppo-att --fov-shape square --fov-size 2` "
    "or pass --models"
)


def transfer_task(episode_set: EpisodeSet) -> TaskConfig:
    """The 2-D task of a configuration with the square FoV of the camera footprint."""
    half = SceneConfig().camera.footprint_half_side
    return make_task(
        episode_set.n_landmarks, horizon=episode_set.horizon, bound=episode_set.bound, fov_shape="square", fov_size=half
    )


def summary_row(
    env_name: str,
    method: str,
    n: int,
    results: Sequence[EpisodeResult],
    fidelity: str | None = None,
    nees: Sequence | None = None,
    nees_image: Sequence | None = None,
) -> dict:
    """One entry of ``results.json``: one env, method, preset and configuration.

    ``sensed_info_mean`` counts each detection with its own V (I/V),
    ``sensed_reward_mean`` in the paper's unit (I/σ² a detection; docs/METHOD.md §4);
    ``detections_in_fov_mean`` the detections whose true centre lay in the footprint.
    ``nees`` and ``nees_image`` hold one array per episode (the NEES of its measured
    landmarks at the end, of the full evaluation posterior and of the one with the
    pose bias known); their means come with the sample count and the 95 % χ² interval
    of docs/METHOD.md §7.
    """
    rewards = np.array([r.reward for r in results])
    sensed = np.array([r.sensed_reward for r in results])
    honest = np.array([r.sensed_info for r in results])
    row = {
        "env": env_name,
        "method": method,
        "fidelity": fidelity,
        "landmarks": n,
        "reward_mean": round(float(rewards.mean()), 4),
        "reward_std": round(float(rewards.std()), 4),
        "sensed_info_mean": round(float(honest.mean()), 4),
        "sensed_reward_mean": round(float(sensed.mean()), 4),
        "sensed_reward_std": round(float(sensed.std()), 4),
        "detections_mean": round(float(np.mean([r.measurements for r in results])), 3),
        "detections_in_fov_mean": round(float(np.mean([r.measurements_in_fov for r in results])), 3),
        "false_association_rate": false_rate(results),
        "mae": round(float(np.mean([r.mae for r in results])), 4),
        "nees_mean": None,
        "nees_image_mean": None,
        "episodes": [{**r.summary(), "measurements": int(r.measurements)} for r in results],
    }
    for key, arrays in (("nees", nees), ("nees_image", nees_image)):
        if arrays is None:
            continue
        values = np.concatenate([np.asarray(v, dtype=float) for v in arrays]) if len(arrays) else np.zeros(0)
        if len(values):
            low, high = nees_interval(len(values))
            row[f"{key}_mean"] = round(float(values.mean()), 4)
            row[f"{key}_samples"] = len(values)
            row[f"{key}_interval"] = [round(low, 4), round(high, 4)]
    return row


def false_rate(results: Sequence[EpisodeResult]) -> float | None:
    """False associations per detection over the episodes (None where the env does not report them)."""
    if any(r.false_associations is None for r in results):
        return None
    total = sum(r.measurements for r in results)
    return round(sum(r.false_associations for r in results) / total, 4) if total else 0.0


def ratio(a: float, b: float) -> float:
    """A / b, NaN where b is not positive."""
    return round(a / b, 4) if b > 0 else float("nan")


def twin_row(twin: dict, mj: dict) -> dict:
    """How well the twin predicts MuJoCo for one method, preset and configuration (ratios twin / MuJoCo)."""
    keys = {"detections": "detections_mean", "sensed_info": "sensed_info_mean", "mae": "mae"}
    out = {"method": mj["method"], "fidelity": mj["fidelity"], "landmarks": mj["landmarks"]}
    for name, key in keys.items():
        out[f"{name}_ratio"] = ratio(twin[key], mj[key])
    # The ratios are rounded to 4 decimals; so is their distance from 1 (1.1 is within ±10 %).
    out["within_target"] = bool(all(round(abs(out[f"{k}_ratio"] - 1.0), 4) <= TWIN_TOLERANCE for k in keys))
    return out


def nees_inside(row: dict, key: str = "nees") -> bool | None:
    """Whether a row's mean NEES lies in its 95 % interval (None without samples)."""
    if row.get(f"{key}_mean") is None:
        return None
    low, high = row[f"{key}_interval"]
    return bool(low <= row[f"{key}_mean"] <= high)


def ranking_rows(rows: Sequence[dict], policy: str) -> list[dict]:
    """In MuJoCo, per preset and configuration: the policy's sensed information against every other method's."""
    out = []
    mj = [r for r in rows if r["env"] == "mujoco"]
    for r in (r for r in mj if r["method"] == policy):
        others = {
            o["method"]: o["sensed_info_mean"]
            for o in mj
            if o["fidelity"] == r["fidelity"] and o["landmarks"] == r["landmarks"] and o["method"] != policy
        }
        baselines = {m: v for m, v in others.items() if m in RANKED_BASELINES}
        out.append({
            "fidelity": r["fidelity"],
            "landmarks": r["landmarks"],
            "method": policy,
            "sensed_info_mean": r["sensed_info_mean"],
            "above": sorted(m for m, v in baselines.items() if r["sensed_info_mean"] > v),
            "below": sorted(m for m, v in baselines.items() if r["sensed_info_mean"] <= v),
            "oracle_ratio": ratio(r["sensed_info_mean"], others["oracle"]) if "oracle" in others else None,
        })  # fmt: skip
    return out


def _detections(r: dict[str, Any]) -> str:
    return f"{cell(r['detections_mean'], '.1f')} ({cell(r['detections_in_fov_mean'], '.1f')})"


def _consistency(r: dict[str, Any]) -> dict[str, Any]:
    """A NEES table line of a MuJoCo row: its samples and means, the interval and whether both lie inside."""
    line = {"nees_samples": 0, "nees_mean": None, "nees_image_mean": None, "interval": None, "inside": None}
    if r.get("nees_mean") is not None:
        low, high = r["nees_interval"]
        inside = all(nees_inside(r, k) in (True, None) for k in ("nees", "nees_image"))
        line = {k: r[k] for k in ("nees_samples", "nees_mean", "nees_image_mean")}
        line |= {"interval": f"[{low:.2f}, {high:.2f}]", "inside": "yes" if inside else "NO"}
    return r | line


CONFIGURATION = tuple(key_columns(("fidelity", "landmarks", "method")))
"""The first columns of every transfer table: which preset, count and method a line is of."""

ENV_COLUMNS = (
    *CONFIGURATION,
    Column("env", "env"),
    Column("reward", "reward_mean", ".2f"),
    Column("sensed info", "sensed_info_mean", ".2f"),
    Column("sensed (paper unit)", "sensed_reward_mean", ".2f"),
    Column("detections (in FoV)", _detections),
    Column("MAE", "mae", ".3f"),
    Column("NEES", "nees_mean", ".2f"),
    Column("NEES (image)", "nees_image_mean", ".2f"),
)
"""Columns of the transfer report's first table: every env of a method side by side."""

TWIN_COLUMNS = (
    *CONFIGURATION,
    Column("detections", "detections_ratio", ".3f"),
    Column("sensed info", "sensed_info_ratio", ".3f"),
    Column("MAE", "mae_ratio", ".3f"),
    Column("within", lambda t: "yes" if t["within_target"] else "NO"),
)
"""Columns of the twin's prediction (twin / MuJoCo ratios)."""

RANKING_COLUMNS = (
    *CONFIGURATION,
    Column("sensed info", "sensed_info_mean", ".2f"),
    Column("above", lambda k: ", ".join(k["above"]) or None),
    Column("not above", lambda k: ", ".join(k["below"]) or None),
    Column("/ oracle", "oracle_ratio", ".3f"),
)
"""Columns of the ranking in MuJoCo."""

CONSISTENCY_COLUMNS = (
    *CONFIGURATION,
    Column("samples N", "nees_samples"),
    Column("mean NEES", "nees_mean", ".2f"),
    Column("image NEES (pose bias known)", "nees_image_mean", ".2f"),
    Column("95 % interval", "interval"),
    Column("inside", "inside"),
    Column("false associations per detection", "false_association_rate", ".3f"),
)
"""Columns of the filter consistency table (rows through :func:`_consistency`)."""


def markdown(rows: list[dict], twins: list[dict], ranking: list[dict]) -> str:
    """The transfer tables: every env side by side, the twin's prediction, the ranking, the NEES."""
    flat = {(r["method"], r["landmarks"]): r for r in rows if r["env"] == "2d"}
    presets = list(dict.fromkeys(r["fidelity"] for r in rows if r["fidelity"] is not None))
    side_by_side = []
    for fidelity in presets:
        for r in rows:
            if r["fidelity"] != fidelity or r["env"] != "mujoco":
                continue
            group = [flat.get((r["method"], r["landmarks"]))]
            group += [t for t in rows if t["env"] == "twin" and t["fidelity"] == fidelity
                      and t["method"] == r["method"] and t["landmarks"] == r["landmarks"]]  # fmt: skip
            side_by_side += [g | {"fidelity": fidelity} for g in [*group, r] if g is not None]
    parts = [
        "# Sim-to-sim transfer: the paper's 2-D, the calibrated 2-D twin and MuJoCo, on the same episodes\n\n"
        "sensed info: log-det gain of the information the detections carry, each with its own V (I/V); "
        "sensed (paper unit): the same with I/σ² a detection; detections: total (of them, true centre in the "
        "footprint). Twin and MuJoCo at a preset share its detection rule, V and own-pose error; the 2-D "
        "column is the paper's sensor (σ = 0.5 m, centre in the footprint, true pose).\n",
        markdown_table(ENV_COLUMNS, side_by_side),
        f"## The twin's prediction of MuJoCo (twin / MuJoCo; target within ±{TWIN_TOLERANCE:.0%})\n",
        markdown_table(TWIN_COLUMNS, twins),
    ]
    if ranking:
        parts += [
            "## Ranking in MuJoCo (sensed info of the policy against the baselines; share of the oracle's)\n",
            markdown_table(RANKING_COLUMNS, ranking),
        ]
    parts += [
        "## Filter consistency in MuJoCo (NEES of the evaluation posteriors, measured landmarks at the episode end)\n",
        markdown_table(CONSISTENCY_COLUMNS, [_consistency(r) for r in rows if r["env"] == "mujoco"]),
    ]
    return "\n".join(parts)


def save_transfer_figure(path: Path, flat: Sequence[EpisodeResult], mj: Sequence[EpisodeResult], task: Any) -> None:
    """2-D (top row) and MuJoCo (bottom row) trajectories of the same episodes."""
    import matplotlib.pyplot as plt

    from sim.render2d import draw_scene

    k = min(FIGURE_COLUMNS, len(flat))
    fig, axes = plt.subplots(2, k, figsize=(3.6 * k, 7.4), squeeze=False)
    for row, (name, results) in enumerate((("2-D", flat), ("MuJoCo", mj))):
        for col in range(k):
            r = results[col]
            title = f"{name}, episode {col}: reward {r.reward:.1f}, MAE {r.mae:.2f}"
            draw_scene(axes[row, col], r.landmarks, r.mean, r.information, r.trajectory, task.sensor, task.bound, title)
    fig.tight_layout()
    save_figure(fig, path, dpi=80)
    plt.close(fig)


def render_video(actor: Actor, env_kwargs: dict, episode: dict, seed: int) -> tuple[bytes, int]:
    """One MuJoCo episode as MP4 bytes (composite frames, substeps included), and its frame count."""
    import cv2

    env = LandmarkLocalizationMuJoCoEnv(**env_kwargs, render_mode="rgb_array", capture_substeps=True)
    try:
        obs, _ = env.reset(seed=seed, options={"landmarks": episode["landmarks"], "agent": episode["agent"]})
        frames = [env.render()]
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(actor(np.asarray(obs)[None])[0])
            frames.extend(env.pop_substep_frames())
            frames.append(env.render())
            done = terminated or truncated
    finally:
        env.close()
    height, width = frames[0].shape[:2]

    def write(tmp: Path) -> None:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), VIDEO_FPS, (width, height))
        if not writer.isOpened():
            raise ValueError(f"OpenCV cannot write MP4 to {tmp}")
        for frame in frames:
            writer.write(np.ascontiguousarray(frame[..., ::-1]))
        writer.release()

    # The worker that renders may not see the driver's output folder: encode here, hand back the bytes.
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "episode.mp4"
        atomic_write(path, write, suffix=".mp4")
        return path.read_bytes(), len(frames)


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    p = cli.Parser(prog="transfer_eval.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="episode file (docs/METHOD.md §6 schema)")
    p.add_argument(
        "--methods", nargs="+", default=[DEFAULT_MODEL], type=method_name,
        help=f"methods: learned families (folders of policies/pretrained/, e.g. {DEFAULT_MODEL}, "
        f"ppo-att-twin-harsh) and planners {list(PLANNER_METHODS)} (default: {DEFAULT_MODEL})",
    )  # fmt: skip
    p.add_argument(
        "--models", type=Path, default=PRETRAINED_DIR / DEFAULT_MODEL,
        help=f"folder with n<N>/seed<S>/ of the method {DEFAULT_MODEL} (others: policies/pretrained/<name>)",
    )  # fmt: skip
    p.add_argument("--seeds", type=cli.non_negative_int, nargs="+", default=list(SEEDS), help="model seeds")
    p.add_argument("--landmarks", type=cli.positive_int, nargs="+", default=None, help="configurations (default: all)")
    p.add_argument(
        "--limit", type=cli.positive_int, default=None, help="only the first LIMIT episodes per configuration"
    )
    p.add_argument(
        "--fidelity", choices=PRESETS, nargs="+", default=list(PRESETS), help="sensor presets (default: all three)"
    )
    p.add_argument(
        "--envs", choices=ENVS, nargs="+", default=list(ENVS),
        help="which sides to run (default: all: the paper's 2-D, the twin of each preset, MuJoCo)",
    )  # fmt: skip
    p.add_argument(
        "--depth-noise", type=cli.non_negative_float, default=None, help="depth noise std of the ideal sensor, m (>= 0)"
    )
    p.add_argument(
        "--twin-calibration", type=Path, nargs="+", default=[], metavar="FILE",
        help="twin calibration files that replace the committed ones of the presets they name (a what-if: "
        "e.g. another navigation error process); recorded with their SHA-256 in results.json",
    )  # fmt: skip
    p.add_argument("--no-video", action="store_true", help="skip the MP4s")
    p.add_argument(
        "--chunk-episodes",
        type=cli.positive_int,
        default=CHUNK_EPISODES,
        help=f"episodes per shard (default {CHUNK_EPISODES}; the results do not depend on it)",
    )
    p.add_argument("--out", type=Path, default=Path("outputs/transfer"), help="output folder (replaced as a whole)")
    add_world_flags(p)
    return p


def method_name(value: str) -> str:
    """A ``--methods`` entry: a planner name or the name of a learned family's folder."""
    if value in PLANNER_METHODS or (value and "/" not in value and not value.startswith(".")):
        return value
    raise argparse.ArgumentTypeError(f"{value!r} is neither a planner {list(PLANNER_METHODS)} nor a family name")


@dataclass(frozen=True)
class TransferJob:
    """One configuration: its (limited) episodes, the 2-D task and each learned method's checkpoints (checked)."""

    episode_set: EpisodeSet
    task: TaskConfig
    checkpoints: dict[str, tuple[Path, ...]]


@dataclass(frozen=True)
class EpisodeShard:
    """Consecutive episodes of one configuration, one method (and seed model), in one env.

    Attributes:
        job: Index of its :class:`TransferJob`.
        task: The configuration's 2-D task.
        depth_noise: The depth noise σ of the ``ideal`` preset, metres (None: the preset's).
        method: A learned family or a planner.
        env: One of :data:`ENVS`.
        fidelity: The preset of the twin or of MuJoCo; None for the paper's 2-D env.
        checkpoint: The seed model that runs these episodes (docs/METHOD.md §6); None for a planner.
        indices: The episodes' indices in the configuration.
        episodes: Their layouts.
        world: The MuJoCo env's world keywords (:mod:`policies.experiments.world`), as pairs.
        twin_calibration: The twin's calibration file where ``--twin-calibration`` replaces the
            preset's committed one; None for the committed one (or outside the twin).

    """

    job: int
    task: TaskConfig
    depth_noise: float | None
    method: str
    env: str
    fidelity: str | None
    checkpoint: Path | None
    indices: range
    episodes: tuple[dict[str, Any], ...]
    world: tuple[tuple[str, Any], ...] = ()
    twin_calibration: str | None = None


@dataclass(frozen=True)
class VideoShard:
    """The video of a configuration's first episode, by the first method's first seed model, with the main preset.

    Attributes:
        job: Index of its :class:`TransferJob`.
        task: The configuration's 2-D task.
        depth_noise: The depth noise σ of the ``ideal`` preset, metres (None: the preset's).
        fidelity: The preset it renders.
        checkpoint: The first seed model.
        episode: The first episode's layout.
        world: The MuJoCo env's world keywords, as pairs.

    """

    job: int
    task: TaskConfig
    depth_noise: float | None
    fidelity: str
    checkpoint: Path
    episode: dict[str, Any]
    world: tuple[tuple[str, Any], ...] = ()


def method_folder(method: str, args: argparse.Namespace) -> Path:
    """Where a learned method's seed models live."""
    return args.models if method == DEFAULT_MODEL else PRETRAINED_DIR / method


def plan(args: argparse.Namespace) -> list[TransferJob]:
    """Read the episodes, load every checkpoint and every twin calibration before anything runs.

    Raises:
        ValueError: Naming the first missing or broken input.

    """
    args.world = world_kwargs(args)
    counts = scene_counts(args, args.landmarks)
    sets = select_configurations(load_episode_file(args.episodes), counts, args.episodes)
    learned = [m for m in dict.fromkeys(args.methods) if m not in PLANNER_METHODS]
    jobs = []
    for n, episode_set in sets.items():
        es = scene_episodes(episode_set.limited(args.limit), args)
        task = transfer_task(es)
        check_episodes(es, task)
        ground = SceneConfig().ground_half_size
        if es.bound > ground:  # the landmarks lie in ±bound; MuJoCo places them on its ground plane
            raise ValueError(
                f"{args.episodes}: configs['{n}'] has bound {es.bound:g} m, but MuJoCo landmarks must lie on "
                f"the ground plane [-{ground:g}, {ground:g}]²"
            )
        checkpoints = {}
        for method in learned:
            root = method_folder(method, args)
            try:
                load_family(root, "", n, args.seeds, observation_space(task))
            except MissingCheckpointError as exc:
                shown = [str(p) for p in exc.missing]
                hint = TRAIN_HINT if method == DEFAULT_MODEL else f"train it or leave {method} out of --methods"
                raise ValueError(
                    f"missing checkpoints of {method}: {shown[:3]}{' …' if len(shown) > 3 else ''}; {hint}"
                ) from None
            checkpoints[method] = tuple(family_paths(root, "", n, args.seeds))
        jobs.append(TransferJob(es, task, checkpoints))
    if "twin" in args.envs:
        if args.depth_noise is not None and "ideal" in args.fidelity:
            raise ValueError(
                "--depth-noise changes the ideal preset, whose twin is calibrated at its own noise: "
                "leave out --depth-noise, or the twin (--envs 2d mujoco)"
            )
        for preset in (p for p in args.fidelity if p in TWIN_PRESETS):
            check_matches(load_calibration(preset), preset)
    args.twin_calibrations = replacement_calibrations(args.twin_calibration, args.fidelity, args.envs)
    return jobs


def replacement_calibrations(files: Sequence[Path], presets: Sequence[str], envs: Sequence[str]) -> dict[str, Path]:
    """The preset each ``--twin-calibration`` file replaces (the one it names), checked before anything runs.

    A replacement keeps the committed calibration's scene (camera, objects, preset settings: the
    same check as the committed one) and may change anything the twin models, such as the
    navigation error process.

    Raises:
        ValueError: For a file that is no calibration, names a preset not run, or repeats a preset.

    """
    out: dict[str, Path] = {}
    if files and "twin" not in envs:
        raise ValueError("--twin-calibration replaces the twin's calibration: add twin to --envs or leave it out")
    for path in files:
        calibration = load_calibration(path)
        if calibration.preset not in presets:
            raise ValueError(
                f"--twin-calibration {path}: its preset {calibration.preset!r} is not among --fidelity "
                f"{list(presets)}; add it or leave the file out"
            )
        if calibration.preset in out:
            raise ValueError(
                f"--twin-calibration: {out[calibration.preset]} and {path} both replace {calibration.preset!r}"
            )
        check_matches(calibration, calibration.preset)
        out[calibration.preset] = path
    return out


def main_preset(presets: Sequence[str]) -> str:
    """The preset of the video and the unsuffixed figure: ``realistic`` where it runs (its flight tilts)."""
    return "realistic" if "realistic" in presets else presets[0]


def env_kwargs(
    task: TaskConfig, fidelity: str, depth_noise: float | None = None, world: tuple[tuple[str, Any], ...] = ()
) -> dict:
    """MuJoCo env keywords of a preset (``depth_noise`` replaces the ``ideal`` preset's depth σ) in a world."""
    if fidelity == "ideal" and depth_noise is not None:
        return {"task": task, "fidelity": with_depth_noise(FidelityConfig.preset("ideal"), depth_noise), **dict(world)}
    return {"task": task, "fidelity": fidelity, **dict(world)}


def sides(envs: Sequence[str], presets: Sequence[str]) -> list[tuple[str, str | None]]:
    """The (env, preset) pairs a configuration runs in."""
    out: list[tuple[str, str | None]] = [("2d", None)] if "2d" in envs else []
    twins = [("twin", p) for p in presets if p in TWIN_PRESETS] if "twin" in envs else []
    return out + twins + ([("mujoco", p) for p in presets] if "mujoco" in envs else [])


def plan_shards(
    jobs: Sequence[TransferJob],
    depth_noise: float | None,
    presets: Sequence[str],
    chunk_episodes: int,
    video: bool,
    methods: Sequence[str] = (DEFAULT_MODEL,),
    envs: Sequence[str] = ENVS,
    world: dict[str, Any] | None = None,
    twin_calibrations: dict[str, Path] | None = None,
) -> list[EpisodeShard | VideoShard]:
    """Split every configuration into episode shards (per method, env and preset; within a seed model's share).

    ``twin_calibrations`` maps a preset to the calibration file its twin runs with in place of the
    committed one.

    Planners split like the learned methods (their randomness is seeded per episode, so the split does not
    change their results). One video per configuration, by the first learned method, where MuJoCo runs.
    """
    shards: list[EpisodeShard | VideoShard] = []
    methods = list(dict.fromkeys(methods))
    pairs = tuple((world or {}).items())
    replaced = {preset: str(path) for preset, path in (twin_calibrations or {}).items()}
    for j, job in enumerate(jobs):
        episodes = job.episode_set.episodes
        learned = [m for m in methods if m in job.checkpoints]
        if video and learned and "mujoco" in envs and presets:
            first = job.checkpoints[learned[0]][0]
            shards.append(VideoShard(j, job.task, depth_noise, main_preset(presets), first, episodes[0], pairs))
        for method in methods:
            paths = job.checkpoints.get(method, (None,) * len(SEEDS))
            for env, fidelity in sides(envs, presets):
                for path, share in zip(paths, protocol_chunks(len(episodes), len(paths)), strict=True):
                    for start in range(share.start, share.stop, chunk_episodes):
                        chunk = range(start, min(start + chunk_episodes, share.stop))
                        part = tuple(episodes[i] for i in chunk)
                        shards.append(EpisodeShard(j, job.task, depth_noise, method, env, fidelity, path, chunk, part,
                                                   pairs if env == "mujoco" else (),
                                                   replaced.get(fidelity) if env == "twin" else None))  # fmt: skip
    # Videos, then MuJoCo, the oracle's plans and the largest configurations (longest episodes) first: short tail.
    return sorted(
        shards,
        key=lambda s: (isinstance(s, EpisodeShard), isinstance(s, EpisodeShard) and s.env != "mujoco",
                       isinstance(s, EpisodeShard) and s.method != "oracle", -s.task.n_landmarks),
    )  # fmt: skip


def shard_actors(shard: EpisodeShard, seeds: Sequence[int]) -> list[Actor]:
    """One actor per episode: the shard's seed model, or a planner seeded by the episode's own seed."""
    if shard.checkpoint is not None:
        actor = model_actor(load_policy(shard.checkpoint, observation_space(shard.task)))
        return [actor] * len(seeds)
    return [make_planner(shard.method, shard.task, [ep], seed=seed) for ep, seed in zip(shard.episodes, seeds,
                                                                                        strict=True)]  # fmt: skip


def run_shard(shard: EpisodeShard | VideoShard) -> Any:
    """Run one shard in this process.

    Returns:
        For an :class:`EpisodeShard`, ``(results in episode order, NEES arrays, image NEES arrays)``
        (the NEES lists are empty outside MuJoCo); for a :class:`VideoShard`, ``(MP4 bytes, frame count)``.

    """
    with inference_threads():
        return _run_shard(shard)


def _run_shard(shard: EpisodeShard | VideoShard) -> Any:
    if isinstance(shard, VideoShard):
        actor = model_actor(load_policy(shard.checkpoint, observation_space(shard.task)))
        kwargs = env_kwargs(shard.task, shard.fidelity, shard.depth_noise, shard.world)
        return render_video(actor, kwargs, shard.episode, episode_seeds([0])[0])
    seeds = episode_seeds(shard.indices)
    actors = shard_actors(shard, seeds)
    if shard.env == "mujoco":
        env = LandmarkLocalizationMuJoCoEnv(**env_kwargs(shard.task, shard.fidelity, shard.depth_noise, shard.world))
    else:
        twin = shard.twin_calibration or shard.fidelity
        env = LandmarkLocalization2DEnv(task=shard.task, sensor_model=twin if shard.env == "twin" else None)
    results, nees, nees_image = [], [], []
    try:
        for actor, episode, seed in zip(actors, shard.episodes, seeds, strict=True):
            results.append(run_episode(actor, env, episode, seed))
            if shard.env == "mujoco":
                nees.append(env.consistency.nees(env.landmarks))
                nees_image.append(env.image_consistency.nees(env.landmarks))
    finally:
        env.close()
    return results, nees, nees_image


@dataclass
class Merged:
    """A configuration's results, merged from its shards.

    Attributes:
        runs: Per (method, env, preset), the results, NEES and image NEES arrays in episode order.
        video: The first episode's MP4 bytes, if rendered.

    """

    runs: dict[tuple[str, str, str | None], tuple[list, list, list]] = field(default_factory=dict)
    video: bytes | None = None


def merge(jobs: Sequence[TransferJob], shards: Sequence[EpisodeShard | VideoShard], partials: Sequence) -> list[Merged]:
    """Each configuration's results per method, env and preset in episode order (and its video)."""
    merged = [Merged() for _ in jobs]
    pairs = list(zip(shards, partials, strict=True))
    episode_parts = sorted(
        ((s, p) for s, p in pairs if isinstance(s, EpisodeShard)), key=lambda sp: (sp[0].job, sp[0].indices.start)
    )
    for shard, part in episode_parts:
        runs = merged[shard.job].runs.setdefault((shard.method, shard.env, shard.fidelity), ([], [], []))
        for into, values in zip(runs, part, strict=True):
            into.extend(values)
    for shard, part in pairs:
        if isinstance(shard, VideoShard):
            merged[shard.job].video = part[0]
    return merged


def run_side(job: TransferJob, method: str, env: str, fidelity: str | None) -> tuple[list[EpisodeResult], list, list]:
    """Every episode of a configuration by one method in one env, in this process (results, NEES, image NEES)."""
    shards = plan_shards([job], None, [fidelity] if fidelity else [], CHUNK_EPISODES, video=False, methods=[method],
                         envs=[env])  # fmt: skip
    shards = [s for s in shards if isinstance(s, EpisodeShard) and s.env == env]
    return merge([job], shards, [run_shard(s) for s in shards])[0].runs[method, env, fidelity]


def run(jobs: list[TransferJob], args: argparse.Namespace, out: Path, executor: cli.Executor = cli.serial_map) -> None:
    """Run every configuration's shards with ``executor``; write results, tables, figures and videos into ``out``."""
    methods = list(dict.fromkeys(args.methods))
    video = not args.no_video
    world = getattr(args, "world", {})
    calibrations = getattr(args, "twin_calibrations", {})
    shards = plan_shards(jobs, args.depth_noise, args.fidelity, args.chunk_episodes, video, methods, args.envs, world,
                         calibrations)  # fmt: skip
    rows: list[dict] = []
    main = main_preset(args.fidelity)
    for job, merged in zip(jobs, merge(jobs, shards, executor(run_shard, shards)), strict=True):
        n = job.episode_set.n_landmarks
        for method in methods:
            for env, fidelity in sides(args.envs, args.fidelity):
                results, nees, nees_image = merged.runs[method, env, fidelity]
                mj = env == "mujoco"
                rows.append(summary_row(env, method, n, results, fidelity, nees if mj else None,
                                        nees_image if mj else None))  # fmt: skip
                r = rows[-1]
                print(
                    f"n={n} {method} {env}{'' if fidelity is None else ' ' + fidelity}: sensed info "
                    f"{r['sensed_info_mean']:.2f}, detections {r['detections_mean']:.1f} "
                    f"({r['detections_in_fov_mean']:.1f} in FoV), MAE {r['mae']:.3f}"
                    + (f", NEES {r['nees_mean']} / image {r['nees_image_mean']}" if mj else ""),
                    flush=True,
                )
        first = methods[0]
        if ("2d", None) in sides(args.envs, args.fidelity) and "mujoco" in args.envs:
            flat = merged.runs[first, "2d", None][0]
            for fidelity in args.fidelity:
                suffix = "" if fidelity == main else f"_{fidelity}"
                mj_results = merged.runs[first, "mujoco", fidelity][0]
                save_transfer_figure(out / f"trajectories_n{n}{suffix}.png", flat, mj_results, job.task)
        if merged.video is not None:
            atomic_write_bytes(out / f"episode_n{n}.mp4", merged.video)
    by = {(r["env"], r["method"], r["fidelity"], r["landmarks"]): r for r in rows}
    twins = [twin_row(by["twin", r["method"], r["fidelity"], r["landmarks"]], r) for r in rows
             if r["env"] == "mujoco" and ("twin", r["method"], r["fidelity"], r["landmarks"]) in by]  # fmt: skip
    ranking = ranking_rows(rows, methods[0]) if len(methods) > 1 else []
    document = {
        "model": str(args.models),
        "methods": methods,
        "episodes_file": str(args.episodes),
        "fidelity": list(args.fidelity),
        "envs": list(args.envs),
        "depth_noise_std": args.depth_noise,
        "twin_tolerance": TWIN_TOLERANCE,
        "results": rows,
        "twin": twins,
        "ranking": ranking,
    }
    if calibrations:  # only where replaced: the committed twins' results.json stays comparable byte for byte
        document["twin_calibrations"] = {
            preset: {"path": str(path), "sha256": file_digest(path)} for preset, path in calibrations.items()
        }
    table = markdown(rows, twins, ranking)
    if calibrations:
        table += (
            "\nTwin calibrations in place of the committed ones: "
            + ", ".join(f"{preset} from `{path}`" for preset, path in calibrations.items())
            + ".\n"
        )
    atomic_write_json(out / "results.json", document)
    if world:
        atomic_write_json(out / "world.json", args.world_record)
    atomic_write_text(out / "transfer.md", table)
    print(table)


def main(argv: list[str] | None = None, backend: cli.Backend | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr for a bad flag or input (nothing written).

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).
        backend: Where the shards run (default: the installed backend, :func:`cli.installed_backend`;
            serially in this process without ``--workers`` / ``--address``).

    """
    start = time.perf_counter()
    try:
        backend = cli.backend_or_installed(backend)
    except cli.BackendError as exc:
        return cli.fail(exc)
    code, args, _ = cli.run_command(build_parser(), argv, backend, plan, run)
    if code:
        return code
    print(f"wrote {args.out}/ (results.json, transfer.md, figures{'' if args.no_video else ', videos'})")
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0
