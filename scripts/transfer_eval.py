"""Sim-to-sim transfer: the same PPO-att policy on the same episodes in 2-D and in MuJoCo.

The 2-D side uses the square FoV of the MuJoCo camera footprint (half-side
2 m), so the only difference between the two columns is the sensor: analytic
measurements with σ = 0.5 m in 2-D, rendered depth + segmentation and
back-projection in MuJoCo. Episode i runs with seed EVAL_SEED + i on both sides
(same initial estimates), and model i of the three seeds runs its share of the
episodes (SPEC §3). Writes to DIR:

    results.json          {"results": [{"env": "2d" | "mujoco", "landmarks", "reward_mean", ...}], "gap": [...]}
    transfer.md           table with the gap and whether the issue's targets are met
    trajectories_n{N}.png 2-D (top) and MuJoCo (bottom) trajectories of the first episodes
    episode_n{N}.mp4      composite video of the first MuJoCo episode

    python scripts/transfer_eval.py --landmarks 5 --out outputs/transfer
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sim.mujoco  # noqa: E402, F401  (selects the OpenGL backend before anything imports mujoco)
from perception.noise import DepthNoise  # noqa: E402
from policies.evaluation import (  # noqa: E402
    EPISODES_FILE,
    PRETRAINED_DIR,
    SEEDS,
    EpisodeResult,
    checkpoint_path,
    episode_seeds,
    load_episode_file,
    load_policy,
    protocol_chunks,
)
from sim.io import atomic_write_json, atomic_write_text, ensure_writable_dir  # noqa: E402
from sim.landmark_env import LandmarkLocalization2DEnv, make_task  # noqa: E402
from sim.mujoco.config import MuJoCoSensorConfig, SceneConfig  # noqa: E402
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv  # noqa: E402

DEFAULT_MODEL = "ppo-att-square"
"""PPO-att trained in 2-D with the square FoV of the camera footprint."""
REWARD_RATIO_TARGET = 0.90
"""Issue 3: MuJoCo reward at least 90 % of the 2-D reward."""
MAE_GAP_TARGET = 0.05
"""Issue 3: MuJoCo MAE at most 0.05 m above the 2-D MAE."""
VIDEO_FPS = 20
"""Frames per second of the videos (substep frames make the motion smooth)."""
FIGURE_COLUMNS = 3
"""Episodes shown per trajectory figure."""


def run_episode(model: Any, env: Any, episode: dict, seed: int) -> tuple[EpisodeResult, int]:
    """Run one fixed episode with deterministic actions.

    Returns:
        The :class:`EpisodeResult` and the number of (landmark, step) measurements.

    """
    obs, _ = env.reset(seed=seed, options={"landmarks": episode["landmarks"], "agent": episode["agent"]})
    total, measurements, spent = 0.0, 0, 0.0
    terminated = truncated = False
    info: dict = {}
    while not (terminated or truncated):
        start = time.perf_counter()
        action, _ = model.predict(obs, deterministic=True)
        spent += time.perf_counter() - start
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        measurements += int(np.sum(info["measured"]))
    base = env.unwrapped
    result = EpisodeResult(
        reward=float(total),
        mae=float(info["mae"]),
        trajectory=base.trajectory,
        landmarks=base.landmarks.copy(),
        mean=base.mean.copy(),
        info=base.info.copy(),
        decision_s=spent / max(1, base.t),
    )
    return result, measurements


def summary_row(env_name: str, n: int, results: Sequence[EpisodeResult], measured: Sequence[int]) -> dict:
    """One entry of ``results.json``."""
    rewards = np.array([r.reward for r in results])
    return {
        "env": env_name,
        "landmarks": n,
        "reward_mean": round(float(rewards.mean()), 4),
        "reward_std": round(float(rewards.std()), 4),
        "mae": round(float(np.mean([r.mae for r in results])), 4),
        "measurements_mean": round(float(np.mean(measured)), 3),
        "episodes": [{**r.summary(), "measurements": int(m)} for r, m in zip(results, measured, strict=True)],
    }


def gap_row(flat: dict, mj: dict) -> dict:
    """Reward ratio and MAE gap of one configuration, and whether the targets are met."""
    ratio = mj["reward_mean"] / flat["reward_mean"] if flat["reward_mean"] > 0 else float("nan")
    gap = mj["mae"] - flat["mae"]
    return {
        "landmarks": flat["landmarks"],
        "reward_ratio": round(ratio, 4),
        "mae_gap": round(gap, 4),
        "meets_target": bool(ratio >= REWARD_RATIO_TARGET and gap <= MAE_GAP_TARGET),
    }


def markdown(rows: list[dict], gaps: list[dict], model: str, noise_std: float) -> str:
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


def save_figure(path: Path, flat: Sequence[EpisodeResult], mj: Sequence[EpisodeResult], task: Any) -> None:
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
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    tmp.replace(path)


def save_video(path: Path, model: Any, env_kwargs: dict, episode: dict, seed: int) -> int:
    """Write one MuJoCo episode as MP4 (composite frames, substeps included); returns the frame count."""
    import cv2

    env = LandmarkLocalizationMuJoCoEnv(**env_kwargs, render_mode="rgb_array", capture_substeps=True)
    try:
        obs, _ = env.reset(seed=seed, options={"landmarks": episode["landmarks"], "agent": episode["agent"]})
        frames = [env.render()]
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            frames.extend(env.pop_substep_frames())
            frames.append(env.render())
            done = terminated or truncated
    finally:
        env.close()
    height, width = frames[0].shape[:2]
    tmp = path.with_name(f".{path.stem}.tmp.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), VIDEO_FPS, (width, height))
    if not writer.isOpened():
        raise ValueError(f"OpenCV cannot write MP4 to {tmp}")
    for frame in frames:
        writer.write(np.ascontiguousarray(frame[..., ::-1]))
    writer.release()
    tmp.replace(path)
    return len(frames)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="episode file (SPEC §3 schema)")
    p.add_argument("--models", type=Path, default=PRETRAINED_DIR / DEFAULT_MODEL, help="folder with n<N>/seed<S>/")
    p.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="model seeds (SPEC: 0 10 100)")
    p.add_argument("--landmarks", type=int, nargs="+", default=None, help="configurations (default: all in file)")
    p.add_argument("--limit", type=int, default=None, help="use only the first LIMIT episodes per configuration")
    p.add_argument("--depth-noise", type=float, default=None, help="depth noise std, m (default: sensor default)")
    p.add_argument("--no-video", action="store_true", help="skip the MP4s")
    p.add_argument("--out", type=Path, default=Path("outputs/transfer"), help="output folder")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    try:
        sets = load_episode_file(args.episodes)
        counts = args.landmarks or sorted(sets)
        missing = [n for n in counts if n not in sets]
        if missing:
            raise ValueError(f"{args.episodes} has no configuration for {missing} landmarks (has {sorted(sets)})")
        if args.limit is not None and args.limit < 1:
            raise ValueError(f"--limit must be >= 1, got {args.limit}")
        if args.depth_noise is not None and not (np.isfinite(args.depth_noise) and args.depth_noise >= 0):
            raise ValueError(f"--depth-noise must be >= 0, got {args.depth_noise}")
        checkpoints = {n: [checkpoint_path("", n, s, args.models) for s in args.seeds] for n in counts}
        absent = [str(p) for paths in checkpoints.values() for p in paths if not p.is_file()]
        if absent:
            raise ValueError(
                f"missing checkpoints: {absent[:3]}{' …' if len(absent) > 3 else ''}; train square-FoV PPO-att "
                "models with `python scripts/train.py --model ppo-att --fov-shape square --fov-size 2` or pass --models"
            )
        out = ensure_writable_dir(args.out)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    default_sensor = MuJoCoSensorConfig()
    noise = default_sensor.depth_noise if args.depth_noise is None else DepthNoise(std=args.depth_noise)
    sensor = MuJoCoSensorConfig(depth_noise=noise, detection=default_sensor.detection)
    half = SceneConfig().camera.footprint_half_side
    rows, gaps, files = [], [], []
    for n in counts:
        eps = sets[n]
        episodes = eps.episodes[: args.limit] if args.limit else eps.episodes
        task = make_task(n, eps.horizon, eps.bound, fov_shape="square", fov_size=half)
        flat_env = LandmarkLocalization2DEnv(task=task)
        mj_kwargs = {"task": task, "sensor": sensor}
        mj_env = LandmarkLocalizationMuJoCoEnv(**mj_kwargs)
        models = [load_policy(p, flat_env.observation_space) for p in checkpoints[n]]
        flat_res, mj_res, flat_meas, mj_meas = [], [], [], []
        for model, chunk in zip(models, protocol_chunks(len(episodes), len(models)), strict=True):
            for i, seed in zip(chunk, episode_seeds(chunk), strict=True):
                r, m = run_episode(model, flat_env, episodes[i], seed)
                flat_res.append(r)
                flat_meas.append(m)
                r, m = run_episode(model, mj_env, episodes[i], seed)
                mj_res.append(r)
                mj_meas.append(m)
        mj_env.close()
        flat_row, mj_row = summary_row("2d", n, flat_res, flat_meas), summary_row("mujoco", n, mj_res, mj_meas)
        rows += [flat_row, mj_row]
        gaps.append(gap_row(flat_row, mj_row))
        figure = out / f"trajectories_n{n}.png"
        save_figure(figure, flat_res, mj_res, task)
        files.append(figure)
        if not args.no_video:
            video = out / f"episode_n{n}.mp4"
            save_video(video, models[0], mj_kwargs, episodes[0], episode_seeds([0])[0])
            files.append(video)
        g = gaps[-1]
        print(
            f"n={n}: 2-D {flat_row['reward_mean']:.2f} / MAE {flat_row['mae']:.3f}, MuJoCo {mj_row['reward_mean']:.2f}"
            f" / MAE {mj_row['mae']:.3f} (ratio {g['reward_ratio']:.3f}, MAE gap {g['mae_gap']:+.3f})"
        )
    document = {
        "model": str(args.models),
        "episodes_file": str(args.episodes),
        "depth_noise_std": noise.std,
        "targets": {"reward_ratio": REWARD_RATIO_TARGET, "mae_gap": MAE_GAP_TARGET},
        "results": rows,
        "gap": gaps,
    }
    atomic_write_json(out / "results.json", document)
    atomic_write_text(out / "transfer.md", markdown(rows, gaps, args.models.name, noise.std))
    print(markdown(rows, gaps, args.models.name, noise.std))
    print(f"wrote {out / 'results.json'}, {out / 'transfer.md'} and {len(files)} figures/videos in {out}")
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
