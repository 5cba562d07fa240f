"""The 2-D-trained joint policies in the MuJoCo scene: ``scripts/exploration_eval.py --env mujoco``.

Each test layout runs twice with the same noise seed (``EVAL_SEED + i``) and the
same seed model (the landmark protocol's shares): in ``JointExploration2D-v0`` and
in :class:`sim.mujoco.exploration_env.JointExplorationMuJoCoEnv`, whose tiles are
read from the rendered depth. The rows carry the same metrics as the 2-D table
(coverage, map error, MAE, reward) plus the share of depth readings that differ
from the true occupancy; ``map_error_gap_pp`` is the MuJoCo map error minus the
2-D one in percentage points. See docs/EXPLORATION.md.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from policies.episodes import EVAL_SEED, protocol_owner
from sim.exploration_env import ExplorationConfig, JointExploration2DEnv
from sim.io import atomic_write_json, atomic_write_text, staged_dir

METRICS = ("coverage", "map_error", "map_error_observed", "mae", "reward")
"""The per-episode metrics both environments report."""


def run_episode(env: Any, model: Any, layout: dict[str, Any], seed: int, frames: list | None = None) -> dict:
    """One deterministic episode of ``model`` in ``env`` on ``layout``; its metrics."""
    options = {k: layout[k] for k in ("landmarks", "agent", "obstacles") if k in layout}
    obs, info = env.reset(seed=seed, options=options)
    total, read, wrong = 0.0, 0, 0
    if frames is not None:
        frames.append(env.render())
    for _ in range(env.config.horizon):
        obs, reward, terminated, _, info = env.step(model.predict(obs, deterministic=True)[0])
        total += reward
        read += info.get("tiles_read", 0)
        wrong += info.get("reading_errors", 0)
        if frames is not None:
            frames.append(env.render())
        if terminated:
            break
    return {
        "coverage": info["coverage"],
        "map_error": info["map_error"],
        "map_error_observed": info["map_error_observed"],
        "mae": info["mae"],
        "reward": total,
        "tiles_read": read,
        "reading_errors": wrong,
    }


def compare(
    family: Sequence[Any],
    layouts: Sequence[dict[str, Any]],
    rho: float,
    video_episode: int | None = None,
    progress: Any = None,
) -> tuple[dict[str, Any], list[np.ndarray]]:
    """The seed models ``family`` on ``layouts`` in 2-D and in MuJoCo; ``(results, video frames)``."""
    from sim.mujoco.exploration_env import JointExplorationMuJoCoEnv

    config = ExplorationConfig(rho=rho)
    flat = JointExploration2DEnv(config=config)
    scene = JointExplorationMuJoCoEnv(config=config, render_mode="rgb_array")
    owners = protocol_owner(len(layouts), len(family))
    per: dict[str, list[dict]] = {"2d": [], "mujoco": []}
    frames: list[np.ndarray] = []
    try:
        for i, layout in enumerate(layouts):
            model = family[owners[i]]
            per["2d"].append(run_episode(flat, model, layout, EVAL_SEED + i))
            record = frames if i == video_episode else None
            per["mujoco"].append(run_episode(scene, model, layout, EVAL_SEED + i, record))
            if progress is not None:
                a, b = per["2d"][-1], per["mujoco"][-1]
                progress(f"layout {i}: map error 2-D {a['map_error']:.4f}, MuJoCo {b['map_error']:.4f}")
    finally:
        scene.close()
    rows = []
    for env_name, episodes in per.items():
        row: dict[str, Any] = {"method": "ppo-joint", "rho": rho, "env": env_name}
        for key in METRICS:
            row[key if key != "reward" else "reward_mean"] = round(float(np.mean([e[key] for e in episodes])), 4)
        row["episodes"] = len(episodes)
        if env_name == "mujoco":
            read = sum(e["tiles_read"] for e in episodes)
            row["depth_reading_error"] = round(sum(e["reading_errors"] for e in episodes) / max(read, 1), 5)
            row["tiles_read"] = read
        rows.append(row)
    gap = 100.0 * (rows[1]["map_error"] - rows[0]["map_error"])
    results = {
        "rows": rows,
        "map_error_gap_pp": round(gap, 3),
        "per_episode": {
            env_name: {k: [round(float(e[k]), 4) for e in eps] for k in METRICS} for env_name, eps in per.items()
        },
    }
    return results, frames


def markdown(results: dict[str, Any]) -> str:
    """The comparison as a Markdown table."""
    keys = ["env", "rho", "coverage", "map_error", "map_error_observed", "mae", "reward_mean", "episodes"]
    lines = ["| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
    for row in results["rows"]:
        lines.append("| " + " | ".join(str(row[k]) for k in keys) + " |")
    lines.append("")
    lines.append(f"MuJoCo map error − 2-D map error: {results['map_error_gap_pp']:+.2f} percentage points")
    return "\n".join(lines) + "\n"


def main_mujoco(args: argparse.Namespace, layouts: list[dict[str, Any]], models: dict[str, dict[float, Any]]) -> int:
    """``exploration_eval --env mujoco``: the committed policies of every ``--rho`` in both environments."""
    import sys

    family_by_rho = models.get("ppo-joint", {})
    rhos = [float(r) for r in args.rho if float(r) in family_by_rho]
    if not rhos:
        print("error: --env mujoco needs the committed ppo-joint policies (policies/pretrained)", file=sys.stderr)
        return 2
    from sim.mujoco.render_episode import write_video

    doc: dict[str, Any] = {"episodes_file": str(args.episodes), "results": {}}
    with staged_dir(args.out) as stage:
        text = []
        for rho in rhos:
            video = args.figure_episode if args.video else None
            results, frames = compare(family_by_rho[rho], layouts, rho, video, progress=print)
            doc["results"][str(rho)] = results
            text.append(markdown(results))
            if frames:
                write_video(Path(stage) / f"episode_rho{rho}.mp4", frames)
        atomic_write_json(Path(stage) / "results.json", doc)
        atomic_write_text(Path(stage) / "results.md", "\n".join(text))
    for rho in rhos:
        print(markdown(doc["results"][str(rho)]))
    print(f"wrote {args.out}/results.json, results.md" + (", episode_rho*.mp4" if args.video else ""))
    return 0
