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
from perception.noise import DepthNoise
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
from policies.rollouts import Actor, EpisodeResult, inference_threads, model_actor, run_episode
from sim.config import TaskConfig
from sim.io import atomic_write, atomic_write_bytes, atomic_write_json, atomic_write_text, save_figure
from sim.landmark_env import LandmarkLocalization2DEnv, make_task, observation_space
from sim.mujoco.config import MuJoCoSensorConfig, SceneConfig
from sim.mujoco.consistency import nees_interval
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.fidelity import PRESETS

DEFAULT_MODEL = "ppo-att-square"
"""PPO-att trained in 2-D with the square FoV of the camera footprint."""
REWARD_RATIO_TARGET = 0.90
"""Transfer criterion: the MuJoCo reward is at least 90 % of the 2-D reward."""
MAE_GAP_TARGET = 0.05
"""Transfer criterion: the MuJoCo MAE is at most 0.05 m above the 2-D MAE."""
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
    env_name: str, n: int, results: Sequence[EpisodeResult], fidelity: str | None = None, nees: Sequence | None = None
) -> dict:
    """One entry of ``results.json``: rewards, MAE, detections and NEES of one env, preset and configuration.

    ``nees`` holds one array per episode (the NEES of its measured landmarks at
    the end); ``nees_mean`` is their mean over all samples, with the sample count
    and the 95 % χ² interval of docs/METHOD.md §7.
    """
    rewards = np.array([r.reward for r in results])
    sensed = np.array([r.sensed_reward for r in results])
    row = {
        "env": env_name,
        "fidelity": fidelity,
        "landmarks": n,
        "reward_mean": round(float(rewards.mean()), 4),
        "reward_std": round(float(rewards.std()), 4),
        "sensed_reward_mean": round(float(sensed.mean()), 4),
        "sensed_reward_std": round(float(sensed.std()), 4),
        "mae": round(float(np.mean([r.mae for r in results])), 4),
        "detections_mean": round(float(np.mean([r.measurements for r in results])), 3),
        "nees_mean": None,
        "episodes": [{**r.summary(), "measurements": int(r.measurements)} for r in results],
    }
    if nees is not None:
        values = np.concatenate([np.asarray(v, dtype=float) for v in nees]) if len(nees) else np.zeros(0)
        if len(values):
            low, high = nees_interval(len(values))
            row["nees_mean"] = round(float(values.mean()), 4)
            row["nees_samples"] = len(values)
            row["nees_interval"] = [round(low, 4), round(high, 4)]
    return row


def gap_row(flat: dict, mj: dict) -> dict:
    """Sensed-reward ratio and MAE gap of one preset and configuration, and whether the criteria are met.

    The criterion is on the *sensed* reward (docs/METHOD.md §4): the paper's
    reward is a function of the trajectory and the estimates and barely moves
    when perception fails; its ratio is kept for reference.
    """
    ratio = mj["sensed_reward_mean"] / flat["sensed_reward_mean"] if flat["sensed_reward_mean"] > 0 else float("nan")
    paper = mj["reward_mean"] / flat["reward_mean"] if flat["reward_mean"] > 0 else float("nan")
    gap = mj["mae"] - flat["mae"]
    nees_ok = None
    if mj.get("nees_mean") is not None:
        low, high = mj["nees_interval"]
        nees_ok = bool(low <= mj["nees_mean"] <= high)
    return {
        "fidelity": mj["fidelity"],
        "landmarks": flat["landmarks"],
        "sensed_ratio": round(ratio, 4),
        "reward_ratio": round(paper, 4),
        "mae_gap": round(gap, 4),
        "meets_target": bool(ratio >= REWARD_RATIO_TARGET and gap <= MAE_GAP_TARGET),
        "nees_consistent": nees_ok,
    }


def markdown(rows: list[dict], gaps: list[dict], model: str) -> str:
    """The transfer table per preset, and the NEES table (docs/METHOD.md §7)."""
    lines = [
        f"# Sim-to-sim transfer of {model} (2-D square FoV → MuJoCo, per sensor fidelity preset)",
        "",
        "Criterion: MuJoCo sensed reward ≥ 0.90 × the 2-D sensed reward, MuJoCo MAE ≤ 2-D MAE + 0.05 m.",
        "",
        "| fidelity | landmarks | 2-D sensed | MuJoCo sensed | sensed ratio | reward 2-D / MuJoCo (ratio) | "
        "detections 2-D / MuJoCo | 2-D MAE | MuJoCo MAE | MAE gap | met |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    by = {(r["env"], r["fidelity"], r["landmarks"]): r for r in rows}
    for g in gaps:
        f, m = by["2d", None, g["landmarks"]], by["mujoco", g["fidelity"], g["landmarks"]]
        lines.append(
            f"| {g['fidelity']} | {g['landmarks']} | {f['sensed_reward_mean']:.2f} | {m['sensed_reward_mean']:.2f} | "
            f"{g['sensed_ratio']:.3f} | {f['reward_mean']:.2f} / {m['reward_mean']:.2f} ({g['reward_ratio']:.3f}) | "
            f"{f['detections_mean']:.1f} / {m['detections_mean']:.1f} | {f['mae']:.3f} | {m['mae']:.3f} | "
            f"{g['mae_gap']:+.3f} | {'yes' if g['meets_target'] else 'NO'} |"
        )
    lines += [
        "",
        "## Filter consistency (NEES of the evaluation posterior, measured landmarks at the episode end)",
        "",
        "| fidelity | landmarks | samples N | mean NEES | 95 % interval | inside |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for g in gaps:
        m = by["mujoco", g["fidelity"], g["landmarks"]]
        if m.get("nees_mean") is None:
            lines.append(f"| {g['fidelity']} | {g['landmarks']} | 0 | — | — | — |")
            continue
        low, high = m["nees_interval"]
        inside = "yes" if g["nees_consistent"] else "NO"
        lines.append(
            f"| {g['fidelity']} | {g['landmarks']} | {m['nees_samples']} | {m['nees_mean']:.2f} | "
            f"[{low:.2f}, {high:.2f}] | {inside} |"
        )
    return "\n".join(lines) + "\n"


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
            draw_scene(axes[row, col], r.landmarks, r.mean, r.info, r.trajectory, task.sensor, task.bound, title)
    fig.tight_layout()
    save_figure(fig, path, dpi=80)
    plt.close(fig)


def save_video(path: Path, actor: Actor, env_kwargs: dict, episode: dict, seed: int) -> int:
    """Write one MuJoCo episode as MP4 (composite frames, substeps included); returns the frame count."""
    data, frames = render_video(actor, env_kwargs, episode, seed)
    atomic_write_bytes(path, data)
    return frames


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
    p.add_argument("--models", type=Path, default=PRETRAINED_DIR / DEFAULT_MODEL, help="folder with n<N>/seed<S>/")
    p.add_argument("--seeds", type=cli.non_negative_int, nargs="+", default=list(SEEDS), help="model seeds")
    p.add_argument("--landmarks", type=cli.positive_int, nargs="+", default=None, help="configurations (default: all)")
    p.add_argument(
        "--limit", type=cli.positive_int, default=None, help="only the first LIMIT episodes per configuration"
    )
    p.add_argument(
        "--fidelity", choices=PRESETS, nargs="+", default=list(PRESETS), help="sensor presets (default: all three)"
    )
    p.add_argument(
        "--depth-noise", type=cli.non_negative_float, default=None, help="depth noise std of the ideal sensor, m (>= 0)"
    )
    p.add_argument("--no-video", action="store_true", help="skip the MP4s")
    p.add_argument(
        "--chunk-episodes",
        type=cli.positive_int,
        default=CHUNK_EPISODES,
        help=f"episodes per shard (default {CHUNK_EPISODES}; the results do not depend on it)",
    )
    p.add_argument("--out", type=Path, default=Path("outputs/transfer"), help="output folder (replaced as a whole)")
    return p


@dataclass(frozen=True)
class TransferJob:
    """One configuration: its (limited) episodes, the 2-D task and the seed models' checkpoints (checked)."""

    episode_set: EpisodeSet
    task: TaskConfig
    checkpoints: tuple[Path, ...]


@dataclass(frozen=True)
class EpisodeShard:
    """Consecutive episodes of one configuration and one seed model, in 2-D or in MuJoCo with one preset.

    Attributes:
        job: Index of its :class:`TransferJob`.
        task: The configuration's 2-D task.
        sensor: The MuJoCo sensor of the ``ideal`` preset.
        fidelity: The MuJoCo sensor preset, or None for the 2-D env.
        checkpoint: The seed model that runs these episodes (docs/METHOD.md §6).
        indices: The episodes' indices in the configuration.
        episodes: Their layouts.

    """

    job: int
    task: TaskConfig
    sensor: MuJoCoSensorConfig
    fidelity: str | None
    checkpoint: Path
    indices: range
    episodes: tuple[dict[str, Any], ...]


@dataclass(frozen=True)
class VideoShard:
    """The video of a configuration's first episode, by its first seed model, with the main preset.

    Attributes:
        job: Index of its :class:`TransferJob`.
        task: The configuration's 2-D task.
        sensor: The MuJoCo sensor of the ``ideal`` preset.
        fidelity: The preset it renders.
        checkpoint: The first seed model.
        episode: The first episode's layout.

    """

    job: int
    task: TaskConfig
    sensor: MuJoCoSensorConfig
    fidelity: str
    checkpoint: Path
    episode: dict[str, Any]


def plan(args: argparse.Namespace) -> list[TransferJob]:
    """Read the episodes and load every checkpoint before anything runs.

    Raises:
        ValueError: Naming the first missing or broken input.

    """
    sets = select_configurations(load_episode_file(args.episodes), args.landmarks, args.episodes)
    jobs = []
    for n, episode_set in sets.items():
        es = episode_set.limited(args.limit)
        task = transfer_task(es)
        check_episodes(es, task)
        ground = SceneConfig().ground_half_size
        if es.bound > ground:  # the landmarks lie in ±bound; MuJoCo places them on its ground plane
            raise ValueError(
                f"{args.episodes}: configs['{n}'] has bound {es.bound:g} m, but MuJoCo landmarks must lie on "
                f"the ground plane [-{ground:g}, {ground:g}]²"
            )
        try:
            load_family(args.models, "", n, args.seeds, observation_space(task))
        except MissingCheckpointError as exc:
            shown = [str(p) for p in exc.missing]
            raise ValueError(
                f"missing checkpoints: {shown[:3]}{' …' if len(shown) > 3 else ''}; {TRAIN_HINT}"
            ) from None
        jobs.append(TransferJob(es, task, tuple(family_paths(args.models, "", n, args.seeds))))
    return jobs


def sensor_config(depth_noise: float | None) -> MuJoCoSensorConfig:
    """The MuJoCo sensor: its defaults, with the depth noise std replaced if given."""
    default = MuJoCoSensorConfig()
    noise = default.depth_noise if depth_noise is None else DepthNoise(std=depth_noise)
    return MuJoCoSensorConfig(depth_noise=noise, detection=default.detection)


def main_preset(presets: Sequence[str]) -> str:
    """The preset of the video and the unsuffixed figure: ``realistic`` where it runs (its flight tilts)."""
    return "realistic" if "realistic" in presets else presets[0]


def env_kwargs(task: TaskConfig, fidelity: str, sensor: MuJoCoSensorConfig) -> dict:
    """MuJoCo env keywords of a preset (the ideal sensor keeps its ``sensor`` settings)."""
    return {"task": task, "fidelity": fidelity, **({"sensor": sensor} if fidelity == "ideal" else {})}


def plan_shards(
    jobs: Sequence[TransferJob],
    sensor: MuJoCoSensorConfig,
    presets: Sequence[str],
    chunk_episodes: int,
    video: bool,
) -> list[EpisodeShard | VideoShard]:
    """Split every configuration into episode shards (2-D, and each preset; within a seed model's share) and videos."""
    shards: list[EpisodeShard | VideoShard] = []
    for j, job in enumerate(jobs):
        episodes = job.episode_set.episodes
        if video:
            shards.append(VideoShard(j, job.task, sensor, main_preset(presets), job.checkpoints[0], episodes[0]))
        for fidelity in (None, *presets):
            for path, share in zip(job.checkpoints, protocol_chunks(len(episodes), len(job.checkpoints)), strict=True):
                for start in range(share.start, share.stop, chunk_episodes):
                    chunk = range(start, min(start + chunk_episodes, share.stop))
                    episode_chunk = tuple(episodes[i] for i in chunk)
                    shards.append(EpisodeShard(j, job.task, sensor, fidelity, path, chunk, episode_chunk))
    # Videos, then MuJoCo before 2-D, the largest configurations (longest episodes) first: the tail is short.
    return sorted(
        shards,
        key=lambda s: (isinstance(s, EpisodeShard), isinstance(s, EpisodeShard) and s.fidelity is None,
                       -s.task.n_landmarks),
    )  # fmt: skip


def run_shard(shard: EpisodeShard | VideoShard) -> Any:
    """Run one shard in this process.

    Returns:
        For a 2-D :class:`EpisodeShard`, its results in episode order; for a MuJoCo one,
        ``(results, NEES of each episode's measured landmarks)``; for a :class:`VideoShard`,
        ``(MP4 bytes, frame count)``.

    """
    with inference_threads():
        return _run_shard(shard)


def _run_shard(shard: EpisodeShard | VideoShard) -> Any:
    actor = model_actor(load_policy(shard.checkpoint, observation_space(shard.task)))
    seeds = episode_seeds([0]) if isinstance(shard, VideoShard) else episode_seeds(shard.indices)
    if isinstance(shard, VideoShard):
        return render_video(actor, env_kwargs(shard.task, shard.fidelity, shard.sensor), shard.episode, seeds[0])
    if shard.fidelity is None:
        flat_env = LandmarkLocalization2DEnv(task=shard.task)
        return [run_episode(actor, flat_env, ep, seed) for ep, seed in zip(shard.episodes, seeds, strict=True)]
    mj_env = LandmarkLocalizationMuJoCoEnv(**env_kwargs(shard.task, shard.fidelity, shard.sensor))
    results, nees = [], []
    try:
        for episode, seed in zip(shard.episodes, seeds, strict=True):
            results.append(run_episode(actor, mj_env, episode, seed))
            nees.append(mj_env.consistency.nees(mj_env.landmarks))
    finally:
        mj_env.close()
    return results, nees


@dataclass
class Merged:
    """A configuration's results, merged from its shards.

    Attributes:
        flat: 2-D results in episode order.
        mujoco: Per preset, the MuJoCo results and NEES arrays in episode order.
        video: The first episode's MP4 bytes, if rendered.

    """

    flat: list[EpisodeResult] = field(default_factory=list)
    mujoco: dict[str, tuple[list[EpisodeResult], list[np.ndarray]]] = field(default_factory=dict)
    video: bytes | None = None


def merge(jobs: Sequence[TransferJob], shards: Sequence[EpisodeShard | VideoShard], partials: Sequence) -> list[Merged]:
    """Each configuration's 2-D and MuJoCo results in episode order (and its video), from the shards' results."""
    merged = [Merged() for _ in jobs]
    pairs = list(zip(shards, partials, strict=True))
    episode_parts = sorted(
        ((s, p) for s, p in pairs if isinstance(s, EpisodeShard)), key=lambda sp: (sp[0].job, sp[0].indices.start)
    )
    for shard, part in episode_parts:
        if shard.fidelity is None:
            merged[shard.job].flat.extend(part)
        else:
            results, nees = merged[shard.job].mujoco.setdefault(shard.fidelity, ([], []))
            results.extend(part[0])
            nees.extend(part[1])
    for shard, part in pairs:
        if isinstance(shard, VideoShard):
            merged[shard.job].video = part[0]
    return merged


def run_flat(job: TransferJob) -> list[EpisodeResult]:
    """Every episode of a configuration in 2-D, each by its protocol seed model, in this process."""
    shards = plan_shards([job], MuJoCoSensorConfig(), (), CHUNK_EPISODES, video=False)
    return merge([job], shards, [run_shard(s) for s in shards])[0].flat


def run_mujoco(
    job: TransferJob, fidelity: str, sensor: MuJoCoSensorConfig
) -> tuple[list[EpisodeResult], list[np.ndarray]]:
    """Every episode in MuJoCo with one preset, in this process; also each episode's NEES."""
    shards = [s for s in plan_shards([job], sensor, (fidelity,), CHUNK_EPISODES, video=False) if s.fidelity]
    return merge([job], shards, [run_shard(s) for s in shards])[0].mujoco[fidelity]


def run(jobs: list[TransferJob], args: argparse.Namespace, out: Path, executor: cli.Executor = cli.serial_map) -> None:
    """Run every configuration's shards with ``executor``; write results, table, figures and videos into ``out``."""
    sensor = sensor_config(args.depth_noise)
    shards = plan_shards(jobs, sensor, args.fidelity, args.chunk_episodes, video=not args.no_video)
    rows, gaps = [], []
    main = main_preset(args.fidelity)
    for job, merged in zip(jobs, merge(jobs, shards, executor(run_shard, shards)), strict=True):
        n = job.episode_set.n_landmarks
        flat = merged.flat
        flat_row = summary_row("2d", n, flat)
        rows.append(flat_row)
        for fidelity in args.fidelity:
            mj, nees = merged.mujoco[fidelity]
            mj_row = summary_row("mujoco", n, mj, fidelity, nees)
            rows.append(mj_row)
            gaps.append(gap_row(flat_row, mj_row))
            suffix = "" if fidelity == main else f"_{fidelity}"
            save_transfer_figure(out / f"trajectories_n{n}{suffix}.png", flat, mj, job.task)
            if merged.video is not None and fidelity == main:
                atomic_write_bytes(out / f"episode_n{n}.mp4", merged.video)
            g = gaps[-1]
            print(
                f"n={n} {fidelity}: sensed 2-D {flat_row['sensed_reward_mean']:.2f} MuJoCo "
                f"{mj_row['sensed_reward_mean']:.2f} (ratio {g['sensed_ratio']:.3f}), MAE {flat_row['mae']:.3f} / "
                f"{mj_row['mae']:.3f} (gap {g['mae_gap']:+.3f}), NEES {mj_row['nees_mean']}",
                flush=True,
            )
    document = {
        "model": str(args.models),
        "episodes_file": str(args.episodes),
        "fidelity": list(args.fidelity),
        "depth_noise_std": sensor.depth_noise.std,
        "targets": {"sensed_ratio": REWARD_RATIO_TARGET, "mae_gap": MAE_GAP_TARGET},
        "results": rows,
        "gap": gaps,
    }
    table = markdown(rows, gaps, args.models.name)
    atomic_write_json(out / "results.json", document)
    atomic_write_text(out / "transfer.md", table)
    print(table)


def main(argv: list[str] | None = None, backend: cli.Backend | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr for a bad flag or input (nothing written).

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).
        backend: Where the shards run (default: serially, in this process).

    """
    start = time.perf_counter()
    code, args, _ = cli.run_command(build_parser(), argv, backend, plan, run)
    if code:
        return code
    print(f"wrote {args.out}/ (results.json, transfer.md, figures{'' if args.no_video else ', videos'})")
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0
