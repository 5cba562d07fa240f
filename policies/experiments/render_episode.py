"""Render an episode headless: RGB, depth and segmentation frames (PNG) and a video.

The agent follows a policy checkpoint (``--policy``), a scripted trajectory
(``--trajectory``: JSON list of [x, y] waypoints, one a step, or of actions with
``--actions``), or random actions (default). Writes to DIR:

    frames/rgb_XXX.png     downward RGB
    frames/depth_XXX.png   16-bit depth in millimetres
    frames/seg_XXX.png     8-bit landmark id + 1 (0 = background)
    episode.mp4            composite video (chase view + sensor panels)
    episode.json           per-step position, reward, measured landmarks and centres

    python scripts/render_episode.py --landmarks 5 --seed 0 --out outputs/render
    python scripts/render_episode.py --policy policies/pretrained/ppo-att-square/n5/seed0/model.zip --out outputs/r
    python scripts/render_episode.py --objects my_scene/meshes --out outputs/render_mine
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from policies.experiments.world import add_world_flags, scene_counts, world_kwargs
from sim.io import atomic_write, atomic_write_json, check_output_location, staged_dir
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv  # its package selects the OpenGL backend first
from sim.mujoco.fidelity import PRESETS

MM_PER_M = 1000.0
"""Depth PNGs store millimetres."""
VIDEO_FPS = 20


def load_waypoints(path: Path, as_actions: bool) -> np.ndarray:
    """Waypoints (k, 2) or actions from a JSON list of pairs.

    Raises:
        ValueError: For a missing or malformed file.

    """
    if not path.is_file():
        raise ValueError(f"trajectory file {path} does not exist")
    try:
        arr = np.asarray(json.loads(path.read_text()), dtype=float)
    except (json.JSONDecodeError, ValueError, TypeError) as exc:
        raise ValueError(f"trajectory file {path} must be a JSON list of [x, y] pairs ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0 or not np.all(np.isfinite(arr)):
        raise ValueError(f"trajectory file {path} must be a non-empty list of finite [x, y] pairs")
    if as_actions and np.abs(arr).max() > 1:
        raise ValueError("actions must lie in [-1, 1]")
    return arr


def main(argv: list[str] | None = None) -> int:
    """Render one episode to ``--out``; returns the exit code (2 for bad input)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--landmarks", type=int, default=None, help="number of landmarks (default 5, or the --scene's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fidelity", choices=PRESETS, default="realistic", help="sensor preset (docs/METHOD.md §7)")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--policy", type=Path, help="SB3 checkpoint (square-FoV PPO-att)")
    source.add_argument("--trajectory", type=Path, help="JSON list of waypoints (or actions with --actions)")
    p.add_argument("--actions", action="store_true", help="--trajectory holds actions in [-1, 1]² instead")
    p.add_argument("--no-frames", action="store_true", help="only the video and episode.json")
    p.add_argument("--out", type=Path, required=True)
    add_world_flags(p)
    args = p.parse_args(argv)
    try:
        check_output_location(args.out)
        if args.landmarks is not None and args.landmarks < 1:
            raise ValueError("--landmarks must be >= 1")
        world = world_kwargs(args)
        args.landmarks = (scene_counts(args, [args.landmarks] if args.landmarks else None) or [5])[0]
        env = LandmarkLocalizationMuJoCoEnv(
            n_landmarks=args.landmarks, render_mode="rgb_array", capture_substeps=True, fidelity=args.fidelity, **world
        )
        model = None
        if args.policy is not None:
            from policies.checkpoints import load_policy

            model = load_policy(args.policy, env.observation_space)
        path = load_waypoints(args.trajectory, args.actions) if args.trajectory else None
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    layout = {"landmarks": [list(p) for p in args.authored.landmarks]} if args.authored else None
    obs, _ = env.reset(seed=args.seed, options=layout)
    video = [env.render()]
    images: dict[str, np.ndarray] = {}
    log = []
    scale = env.task.action_scale
    for t in range(env.task.horizon):
        if model is not None:
            action = model.predict(obs, deterministic=True)[0]
        elif path is not None and t < len(path):
            action = path[t] if args.actions else np.clip((path[t] - env.agent) / scale, -1, 1)
        elif path is not None:
            action = np.zeros(2)
        else:
            action = rng.uniform(-1, 1, 2)
        obs, reward, terminated, _, info = env.step(action)
        video += env.pop_substep_frames() + [env.render()]
        if not args.no_frames:
            depth, labels = env.last_sensor_images
            rgb = env.downward_rgb()
            images[f"rgb_{t:03d}.png"] = rgb[..., ::-1]
            images[f"depth_{t:03d}.png"] = np.clip(depth * MM_PER_M, 0, 65535).astype(np.uint16)
            images[f"seg_{t:03d}.png"] = (labels + 1).astype(np.uint8)
        log.append(
            {
                "step": t + 1,
                "agent": env.agent.round(4).tolist(),
                "reward": round(float(reward), 6),
                "measured": np.flatnonzero(info["measured"]).tolist(),
                "centres": {str(j): np.round(z, 4).tolist() for j, z in info["measurements"].items()},
                "mae": round(info["mae"], 6),
            }
        )
        if terminated:
            break
    env.close()
    # Built beside --out and moved into place whole: a folder never mixes two runs.
    with staged_dir(args.out) as stage:
        if images:
            (stage / "frames").mkdir()
        for name, image in images.items():
            atomic_write(stage / "frames" / name, lambda tmp, image=image: write_png(tmp, image))
        write_video(stage / "episode.mp4", video)
        record = {"seed": args.seed, "steps": log} | ({"world": args.world_record} if world else {})
        atomic_write_json(stage / "episode.json", record)
    print(f"wrote {len(video)} video frames to {args.out / 'episode.mp4'} and {len(log)} steps to {args.out}")
    return 0


def write_png(path: Path, image: np.ndarray) -> None:
    """Write ``image`` (BGR, 16-bit or 8-bit) to ``path`` as PNG."""
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def write_video(path: Path, frames: list[np.ndarray]) -> None:
    """Write RGB ``frames`` as an MP4 (mp4v) at ``VIDEO_FPS``."""
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), VIDEO_FPS, (w, h))
    for frame in frames:
        writer.write(np.ascontiguousarray(frame[..., ::-1]))
    writer.release()
