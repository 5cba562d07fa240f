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
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sim.mujoco  # noqa: E402, F401  (selects the OpenGL backend first)
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv  # noqa: E402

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
    import cv2

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--landmarks", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    source = p.add_mutually_exclusive_group()
    source.add_argument("--policy", type=Path, help="SB3 checkpoint (square-FoV PPO-att)")
    source.add_argument("--trajectory", type=Path, help="JSON list of waypoints (or actions with --actions)")
    p.add_argument("--actions", action="store_true", help="--trajectory holds actions in [-1, 1]² instead")
    p.add_argument("--no-frames", action="store_true", help="only the video and episode.json")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    try:
        if args.landmarks < 1:
            raise ValueError("--landmarks must be >= 1")
        env = LandmarkLocalizationMuJoCoEnv(n_landmarks=args.landmarks, render_mode="rgb_array", capture_substeps=True)
        model = None
        if args.policy is not None:
            from policies.evaluation import load_policy

            model = load_policy(args.policy, env.observation_space)
        path = load_waypoints(args.trajectory, args.actions) if args.trajectory else None
        frames_dir = args.out / "frames"
        frames_dir.mkdir(parents=True, exist_ok=True)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    obs, _ = env.reset(seed=args.seed)
    video = [env.render()]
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
            cv2.imwrite(str(frames_dir / f"rgb_{t:03d}.png"), rgb[..., ::-1])
            cv2.imwrite(str(frames_dir / f"depth_{t:03d}.png"), np.clip(depth * MM_PER_M, 0, 65535).astype(np.uint16))
            cv2.imwrite(str(frames_dir / f"seg_{t:03d}.png"), (labels + 1).astype(np.uint8))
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
    h, w = video[0].shape[:2]
    writer = cv2.VideoWriter(str(args.out / "episode.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), VIDEO_FPS, (w, h))
    for frame in video:
        writer.write(np.ascontiguousarray(frame[..., ::-1]))
    writer.release()
    (args.out / "episode.json").write_text(json.dumps({"seed": args.seed, "steps": log}, indent=2) + "\n")
    print(f"wrote {len(video)} video frames to {args.out / 'episode.mp4'} and {len(log)} steps to {frames_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
