"""The 2-D-trained joint policies in the MuJoCo scene: ``scripts/exploration_eval.py --env mujoco``.

Each test layout runs with the same noise seed (``EVAL_SEED + i``) and the same
seed model (the landmark protocol's shares) in ``JointExploration2D-v0`` and in
:class:`sim.mujoco.exploration_env.JointExplorationMuJoCoEnv` at every requested
fidelity preset (obstacle meshes, flight model, own-pose error, stereo depth,
rendered and detected landmarks). The rows carry the 2-D table's metrics
(coverage, map error, map error on the measured tiles, MAE, reward) plus the
depth reading's counts (tiles read, reading errors, hidden tiles) and the
landmark detections; ``map_error_gap_pp[preset]`` is the MuJoCo map error minus
the 2-D one in percentage points. See docs/EXPLORATION.md.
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
from sim.markdown import key_columns, markdown_table

METRICS = ("coverage", "map_error", "map_error_observed", "mae", "reward")
"""The per-episode metrics both environments report."""
COUNTS = ("tiles_read", "reading_errors", "tiles_hidden", "landmark_measurements")
"""Per-episode sums of the MuJoCo sensor's counts."""
DEFAULT_FIDELITY = "realistic"
"""The preset ``--fidelity`` defaults to (the landmark MuJoCo test's default)."""


def run_episode(env: Any, model: Any, layout: dict[str, Any], seed: int, frames: list | None = None) -> dict:
    """One deterministic episode of ``model`` in ``env`` on ``layout``; its metrics and sensor counts."""
    options = {k: layout[k] for k in ("landmarks", "agent", "obstacles") if k in layout}
    obs, info = env.reset(seed=seed, options=options)
    total = 0.0
    counts = dict.fromkeys(COUNTS, 0)
    if frames is not None:
        frames.append(env.render())
    for _ in range(env.config.horizon):
        obs, reward, terminated, _, info = env.step(model.predict(obs, deterministic=True)[0])
        total += reward
        for key in COUNTS[:3]:
            counts[key] += int(info.get(key, 0))
        counts["landmark_measurements"] += int(np.sum(info["measured"]))
        if frames is not None:
            frames.append(env.render())
        if terminated:
            break
    return {**{k: float(info[k]) for k in METRICS if k != "reward"}, "reward": total, **counts}


def summary_row(episodes: Sequence[dict], **keys: Any) -> dict[str, Any]:
    """Mean metrics and summed counts of a list of episodes, with ``keys`` first."""
    row: dict[str, Any] = dict(keys)
    for key in METRICS:
        row[key if key != "reward" else "reward_mean"] = round(float(np.mean([e[key] for e in episodes])), 4)
    for key in COUNTS:
        row[key] = int(sum(e[key] for e in episodes))
    row["reading_error_share"] = round(row["reading_errors"] / max(row["tiles_read"], 1), 5)
    row["episodes"] = len(episodes)
    return row


def compare(
    family: Sequence[Any],
    layouts: Sequence[dict[str, Any]],
    rho: float,
    fidelities: Sequence[str] = (DEFAULT_FIDELITY,),
    video_episode: int | None = None,
    progress: Any = None,
    world: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[str, list[np.ndarray]]]:
    """The seed models ``family`` on ``layouts`` in 2-D and in MuJoCo at each preset; ``(results, frames)``.

    ``frames[preset]`` is the video of layout ``video_episode`` (empty when None); ``world``
    holds the MuJoCo env's world keywords (:mod:`policies.experiments.world`). The
    policies run with :data:`policies.rollouts.INFERENCE_THREADS` torch threads, so the
    results do not depend on the machine's core count.
    """
    from policies.rollouts import inference_threads

    with inference_threads():
        return _compare(family, layouts, rho, fidelities, video_episode, progress, world or {})


def _compare(
    family: Sequence[Any],
    layouts: Sequence[dict[str, Any]],
    rho: float,
    fidelities: Sequence[str],
    video_episode: int | None,
    progress: Any,
    world: dict[str, Any],
) -> tuple[dict[str, Any], dict[str, list[np.ndarray]]]:
    from sim.mujoco.exploration_env import JointExplorationMuJoCoEnv

    config = ExplorationConfig(rho=rho)
    flat = JointExploration2DEnv(config=config)
    owners = protocol_owner(len(layouts), len(family))
    per: dict[str, list[dict]] = {"2d": [run_episode(flat, family[owners[i]], lay, EVAL_SEED + i)
                                         for i, lay in enumerate(layouts)]}  # fmt: skip
    frames: dict[str, list[np.ndarray]] = {}
    for preset in fidelities:
        scene = JointExplorationMuJoCoEnv(fidelity=preset, config=config, render_mode="rgb_array", **world)
        per[preset], frames[preset] = [], []
        try:
            for i, layout in enumerate(layouts):
                record = frames[preset] if i == video_episode else None
                per[preset].append(run_episode(scene, family[owners[i]], layout, EVAL_SEED + i, record))
                if progress is not None:
                    a, b = per["2d"][i], per[preset][-1]
                    progress(
                        f"rho={rho} {preset} layout {i}: map error 2-D {a['map_error']:.4f}, MuJoCo "
                        f"{b['map_error']:.4f}; {b['reading_errors']}/{b['tiles_read']} readings wrong"
                    )
        finally:
            scene.close()
    rows = [summary_row(per["2d"], method="ppo-joint", rho=rho, env="2d", fidelity="-")]
    rows += [summary_row(per[p], method="ppo-joint", rho=rho, env="mujoco", fidelity=p) for p in fidelities]
    base = rows[0]
    results = {
        "rows": rows,
        "map_error_gap_pp": {r["fidelity"]: round(100.0 * (r["map_error"] - base["map_error"]), 3) for r in rows[1:]},
        "map_error_observed_gap_pp": {
            r["fidelity"]: round(100.0 * (r["map_error_observed"] - base["map_error_observed"]), 3) for r in rows[1:]
        },
        "per_episode": {
            name: {k: [round(float(e[k]), 4) for e in eps] for k in (*METRICS, *COUNTS)} for name, eps in per.items()
        },
    }
    return results, frames


MARKDOWN_KEYS = (
    "env",
    "fidelity",
    "rho",
    "coverage",
    "map_error",
    "map_error_observed",
    "mae",
    "reward_mean",
    "tiles_read",
    "reading_errors",
    "tiles_hidden",
    "episodes",
)
"""Columns of the Markdown table."""


def markdown(results: dict[str, Any]) -> str:
    """The comparison as a Markdown table plus the gap of every preset."""
    lines = [markdown_table(key_columns(MARKDOWN_KEYS), results["rows"])]
    for preset, gap in results["map_error_gap_pp"].items():
        observed = results["map_error_observed_gap_pp"][preset]
        lines.append(
            f"MuJoCo ({preset}) map error − 2-D map error: {gap:+.2f} percentage points "
            f"(on the measured tiles: {observed:+.2f})"
        )
    return "\n".join(lines) + "\n"


def check_fidelities(names: Sequence[str] | None) -> list[str]:
    """The ``--fidelity`` presets (default: :data:`DEFAULT_FIDELITY`).

    Raises:
        ValueError: For an unknown or repeated preset name.

    """
    from sim.mujoco.fidelity import PRESETS

    names = list(names or [DEFAULT_FIDELITY])
    bad = [n for n in names if n not in PRESETS]
    if bad:
        raise ValueError(f"unknown --fidelity preset(s) {bad}; choose from {list(PRESETS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--fidelity lists a preset twice: {names}")
    return names


def main_mujoco(args: argparse.Namespace, layouts: list[dict[str, Any]], models: dict[str, dict[float, Any]]) -> int:
    """``exploration_eval --env mujoco``: the committed policies of every ``--rho`` at every ``--fidelity``."""
    import sys

    try:
        fidelities = check_fidelities(getattr(args, "fidelity", None))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    family_by_rho = models.get("ppo-joint", {})
    rhos = [float(r) for r in args.rho if float(r) in family_by_rho]
    if not rhos:
        print("error: --env mujoco needs the committed ppo-joint policies (policies/pretrained)", file=sys.stderr)
        return 2
    from policies.experiments.render_episode import write_video

    doc: dict[str, Any] = {"episodes_file": str(args.episodes), "fidelity": fidelities, "results": {}}
    if args.world:
        doc["world"] = args.world_record
    with staged_dir(args.out) as stage:
        text = []
        for rho in rhos:
            video = args.figure_episode if args.video else None
            results, frames = compare(family_by_rho[rho], layouts, rho, fidelities, video, print, args.world)
            doc["results"][str(rho)] = results
            text.append(markdown(results))
            for preset, episode_frames in frames.items():
                if episode_frames:
                    write_video(Path(stage) / f"episode_{preset}_rho{rho}.mp4", episode_frames)
        atomic_write_json(Path(stage) / "results.json", doc)
        atomic_write_text(Path(stage) / "results.md", "\n".join(text))
    for rho in rhos:
        print(markdown(doc["results"][str(rho)]))
    print(f"wrote {args.out}/results.json, results.md" + (", episode_*_rho*.mp4" if args.video else ""))
    return 0
