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
    trajectories_n{N}.png 2-D (top) and MuJoCo (bottom) trajectories of the first episodes
    episode_n{N}.mp4      composite video of the first MuJoCo episode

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
from dataclasses import dataclass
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
    episode_seeds,
    load_episode_file,
    protocol_chunks,
    select_configurations,
)
from policies.experiments import cli
from policies.rollouts import Actor, EpisodeResult, model_actor, run_episode
from sim.config import TaskConfig
from sim.io import atomic_write, atomic_write_bytes, atomic_write_json, atomic_write_text, save_figure
from sim.landmark_env import LandmarkLocalization2DEnv, make_task, observation_space
from sim.mujoco.config import MuJoCoSensorConfig, SceneConfig
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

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


def summary_row(env_name: str, n: int, results: Sequence[EpisodeResult]) -> dict:
    """One entry of ``results.json``: reward, MAE and measurement counts of one env and configuration."""
    rewards = np.array([r.reward for r in results])
    return {
        "env": env_name,
        "landmarks": n,
        "reward_mean": round(float(rewards.mean()), 4),
        "reward_std": round(float(rewards.std()), 4),
        "mae": round(float(np.mean([r.mae for r in results])), 4),
        "measurements_mean": round(float(np.mean([r.measurements for r in results])), 3),
        "episodes": [{**r.summary(), "measurements": int(r.measurements)} for r in results],
    }


def gap_row(flat: dict, mj: dict) -> dict:
    """Reward ratio and MAE gap of one configuration, and whether the transfer criteria are met."""
    ratio = mj["reward_mean"] / flat["reward_mean"] if flat["reward_mean"] > 0 else float("nan")
    gap = mj["mae"] - flat["mae"]
    return {
        "landmarks": flat["landmarks"],
        "reward_ratio": round(ratio, 4),
        "mae_gap": round(gap, 4),
        "meets_target": bool(ratio >= REWARD_RATIO_TARGET and gap <= MAE_GAP_TARGET),
    }


def markdown(rows: list[dict], gaps: list[dict], model: str, noise_std: float) -> str:
    """The transfer table: a line per configuration with both rewards, the ratio and the MAE gap."""
    lines = [
        f"# Sim-to-sim transfer of {model} (2-D square FoV → MuJoCo, depth noise σ = {noise_std:g} m)",
        "",
        "| landmarks | 2-D reward | MuJoCo reward | ratio (≥ 0.90) | 2-D MAE | MuJoCo MAE | MAE gap (≤ 0.05) | met |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    by = {(r["env"], r["landmarks"]): r for r in rows}
    for g in gaps:
        f, m = by["2d", g["landmarks"]], by["mujoco", g["landmarks"]]
        lines.append(
            f"| {g['landmarks']} | {f['reward_mean']:.2f} ± {f['reward_std']:.2f} | "
            f"{m['reward_mean']:.2f} ± {m['reward_std']:.2f} | {g['reward_ratio']:.3f} | {f['mae']:.3f} | "
            f"{m['mae']:.3f} | {g['mae_gap']:+.3f} | {'yes' if g['meets_target'] else 'NO'} |"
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
    p.add_argument("--depth-noise", type=cli.non_negative_float, default=None, help="depth noise std, m (>= 0)")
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
    """Consecutive episodes of one configuration and one seed model, run in 2-D and in MuJoCo.

    Attributes:
        job: Index of its :class:`TransferJob`.
        task: The configuration's 2-D task.
        sensor: The MuJoCo sensor.
        checkpoint: The seed model that runs these episodes (docs/METHOD.md §6).
        indices: The episodes' indices in the configuration.
        episodes: Their layouts.

    """

    job: int
    task: TaskConfig
    sensor: MuJoCoSensorConfig
    checkpoint: Path
    indices: range
    episodes: tuple[dict[str, Any], ...]


@dataclass(frozen=True)
class VideoShard:
    """The video of a configuration's first episode, by its first seed model.

    Attributes:
        job: Index of its :class:`TransferJob`.
        task: The configuration's 2-D task.
        sensor: The MuJoCo sensor.
        checkpoint: The first seed model.
        episode: The first episode's layout.

    """

    job: int
    task: TaskConfig
    sensor: MuJoCoSensorConfig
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


def plan_shards(
    jobs: Sequence[TransferJob], sensor: MuJoCoSensorConfig, chunk_episodes: int, video: bool
) -> list[EpisodeShard | VideoShard]:
    """Split every configuration into episode shards (within a seed model's share) and, if asked, a video shard."""
    shards: list[EpisodeShard | VideoShard] = []
    for j, job in enumerate(jobs):
        episodes = job.episode_set.episodes
        if video:  # the longest shard first, so it does not trail the others
            shards.append(VideoShard(j, job.task, sensor, job.checkpoints[0], episodes[0]))
        for path, share in zip(job.checkpoints, protocol_chunks(len(episodes), len(job.checkpoints)), strict=True):
            for start in range(share.start, share.stop, chunk_episodes):
                chunk = range(start, min(start + chunk_episodes, share.stop))
                shards.append(EpisodeShard(j, job.task, sensor, path, chunk, tuple(episodes[i] for i in chunk)))
    # Videos, then the largest configurations (longest episodes) first: the last shards to finish are short.
    return sorted(shards, key=lambda s: (isinstance(s, EpisodeShard), -s.task.n_landmarks))


def run_shard(shard: EpisodeShard | VideoShard) -> Any:
    """Run one shard in this process.

    Returns:
        For an :class:`EpisodeShard`, ``(2-D results, MuJoCo results)`` of its episodes in
        order; for a :class:`VideoShard`, ``(MP4 bytes, frame count)``.

    """
    actor = model_actor(load_policy(shard.checkpoint, observation_space(shard.task)))
    if isinstance(shard, VideoShard):
        return render_video(actor, {"task": shard.task, "sensor": shard.sensor}, shard.episode, episode_seeds([0])[0])
    flat_env = LandmarkLocalization2DEnv(task=shard.task)
    mj_env = LandmarkLocalizationMuJoCoEnv(task=shard.task, sensor=shard.sensor)
    flat, mj = [], []
    try:
        for episode, seed in zip(shard.episodes, episode_seeds(shard.indices), strict=True):
            flat.append(run_episode(actor, flat_env, episode, seed))
            mj.append(run_episode(actor, mj_env, episode, seed))
    finally:
        mj_env.close()
    return flat, mj


@dataclass
class Merged:
    """A configuration's results, merged from its shards.

    Attributes:
        flat: 2-D results in episode order.
        mujoco: MuJoCo results in episode order.
        video: The first episode's MP4 bytes, if rendered.

    """

    flat: list[EpisodeResult]
    mujoco: list[EpisodeResult]
    video: bytes | None = None


def merge(jobs: Sequence[TransferJob], shards: Sequence[EpisodeShard | VideoShard], partials: Sequence) -> list[Merged]:
    """Each configuration's 2-D and MuJoCo results in episode order (and its video), from the shards' results."""
    merged = [Merged([], []) for _ in jobs]
    episode_parts = sorted(
        ((s, p) for s, p in zip(shards, partials, strict=True) if isinstance(s, EpisodeShard)),
        key=lambda sp: (sp[0].job, sp[0].indices.start),
    )
    for shard, (flat, mj) in episode_parts:
        merged[shard.job].flat.extend(flat)
        merged[shard.job].mujoco.extend(mj)
    for shard, part in zip(shards, partials, strict=True):
        if isinstance(shard, VideoShard):
            merged[shard.job].video = part[0]
    return merged


def run_job(job: TransferJob, sensor: MuJoCoSensorConfig) -> tuple[list[EpisodeResult], list[EpisodeResult]]:
    """Every episode of a configuration in 2-D and in MuJoCo, each by its protocol seed model, in this process."""
    shards = plan_shards([job], sensor, CHUNK_EPISODES, video=False)
    merged = merge([job], shards, [run_shard(s) for s in shards])[0]
    return merged.flat, merged.mujoco


def run(jobs: list[TransferJob], args: argparse.Namespace, out: Path, executor: cli.Executor = cli.serial_map) -> None:
    """Run every configuration's shards with ``executor``; write results, table, figures and videos into ``out``."""
    sensor = sensor_config(args.depth_noise)
    shards = plan_shards(jobs, sensor, args.chunk_episodes, video=not args.no_video)
    rows, gaps = [], []
    for job, merged in zip(jobs, merge(jobs, shards, executor(run_shard, shards)), strict=True):
        n = job.episode_set.n_landmarks
        flat, mj = merged.flat, merged.mujoco
        flat_row, mj_row = summary_row("2d", n, flat), summary_row("mujoco", n, mj)
        rows += [flat_row, mj_row]
        gaps.append(gap_row(flat_row, mj_row))
        save_transfer_figure(out / f"trajectories_n{n}.png", flat, mj, job.task)
        if merged.video is not None:
            atomic_write_bytes(out / f"episode_n{n}.mp4", merged.video)
        g = gaps[-1]
        print(
            f"n={n}: 2-D {flat_row['reward_mean']:.2f} / MAE {flat_row['mae']:.3f}, MuJoCo {mj_row['reward_mean']:.2f}"
            f" / MAE {mj_row['mae']:.3f} (ratio {g['reward_ratio']:.3f}, MAE gap {g['mae_gap']:+.3f})"
        )
    document = {
        "model": str(args.models),
        "episodes_file": str(args.episodes),
        "depth_noise_std": sensor.depth_noise.std,
        "targets": {"reward_ratio": REWARD_RATIO_TARGET, "mae_gap": MAE_GAP_TARGET},
        "results": rows,
        "gap": gaps,
    }
    table = markdown(rows, gaps, args.models.name, sensor.depth_noise.std)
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
    try:
        args = cli.parse_args(build_parser(), argv, backend)
        cli.check_output(args.out)
        jobs = plan(args)
    except ValueError as exc:
        return cli.fail(exc)
    try:
        with cli.executor_of(backend, args) as executor:
            cli.write_staged(args.out, lambda stage: run(jobs, args, stage, executor))
    except cli.RUN_ERRORS as exc:
        return cli.fail(exc)
    print(f"wrote {args.out}/ (results.json, transfer.md, figures{'' if args.no_video else ', videos'})")
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0
