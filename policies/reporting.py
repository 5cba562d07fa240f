"""Reporting results: result rows, timing rows, tables beside the paper's, figures.

Result rows hold only what the seeded episodes determine (rewards, errors), so the
results file of a rerun is byte-identical; wall-clock decision times go to separate
timing rows (:func:`timing_row`), written to their own file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from policies.rollouts import EpisodeResult
from sim.config import TaskConfig
from sim.io import save_figure
from sim.markdown import Column, markdown_table

PAPER_TABLE: dict[tuple[str, bool], dict[int, tuple[float, float, float]]] = {
    ("iCR-landmark", False): {3: (11.93, 6.71, 0.37), 5: (20.57, 7.58, 0.34), 8: (29.18, 10.0, 0.36)},
    ("iCR-landmark", True): {3: (13.3, 5.32, 0.37), 5: (18.43, 6.48, 0.39), 8: (25.31, 7.69, 0.34)},
    ("ppo-mlp", False): {3: (16.39, 4.82, 0.34), 5: (18.97, 6.23, 0.36), 8: (16.36, 10.39, 0.37)},
    ("ppo-mlp", True): {3: (16.27, 4.9, 0.32), 5: (15.26, 6.39, 0.36), 8: (16.78, 9.64, 0.37)},
    ("ppo-att", False): {3: (18.54, 2.9, 0.29), 5: (30.27, 3.0, 0.31), 8: (38.25, 8.0, 0.35)},
    ("ppo-att", True): {3: (18.13, 3.3, 0.32), 5: (26.53, 6.17, 0.33), 8: (30.15, 11.03, 0.36)},
}
"""The paper's Table I: (method, with motion noise) -> landmarks -> (reward mean, std, MAE)."""

PAPER_NAMES = {"ppo-att": "ppo-att", "ppo-mlp": "ppo-mlp", "icr": "iCR-landmark"}
"""Our method names that have a row in the paper's Table I, and that row's key in PAPER_TABLE."""


def result_row(method: str, n_landmarks: int, motion_noise: float, results: Sequence[EpisodeResult]) -> dict:
    """One row of a results file: reward mean ± std and MAE over the episodes, and each episode."""
    rewards = np.array([r.reward for r in results])
    return {
        "model": method,
        "landmarks": n_landmarks,
        "motion_noise": motion_noise,
        "reward_mean": round(float(rewards.mean()), 4),
        "reward_std": round(float(rewards.std()), 4),
        **sensed_column(results),
        "mae": round(float(np.mean([r.mae for r in results])), 4),
        "episodes": [r.summary() for r in results],
    }


SENSED_COLUMN = Column("sensed reward", "sensed_reward_mean", ".2f")
"""The sensed-reward column of the tables (docs/METHOD.md §4), for ``extra_columns``."""


def sensed_column(results: Sequence[EpisodeResult]) -> dict[str, float]:
    """``{"sensed_reward_mean": ...}`` where every episode carries its sensed return, else ``{}``."""
    values = [r.sensed_reward for r in results]
    if not values or any(v is None for v in values):
        return {}
    return {"sensed_reward_mean": round(float(np.mean(values)), 4)}


def decision_ms(results: Sequence[EpisodeResult]) -> float:
    """Mean wall time of one decision over the episodes, milliseconds (rounded)."""
    return round(1e3 * float(np.mean([r.decision_s for r in results])), 4)


def timing_row(method: str, n_landmarks: int, motion_noise: float, **times: float) -> dict[str, Any]:
    """One row of a timings file: the row's keys and its wall times (e.g. ``decision_ms``)."""
    return {"method": method, "landmarks": n_landmarks, "motion_noise": motion_noise, **times}


def paper_entry(method: str, n_landmarks: int, noisy: bool) -> str:
    """The paper's Table I cell for a method, or an em dash."""
    cell = PAPER_TABLE.get((PAPER_NAMES.get(method, method), noisy), {}).get(n_landmarks)
    return f"{cell[0]:.2f} ± {cell[1]:.2f}, {cell[2]:.2f}" if cell else "—"


def paper_comparison_table(
    rows: Sequence[dict], method_key: str = "model", extra_columns: Sequence[Column] = ()
) -> str:
    """Markdown table of result rows beside the paper's Table I values.

    Args:
        rows: Result rows (see :func:`result_row`).
        method_key: Key of the method name in a row.
        extra_columns: Further columns after the MAE, e.g. ``Column("decision ms", "decision_ms", ".3f")``.

    """

    def paper(r: dict) -> str:
        return paper_entry(r[method_key], r["landmarks"], r.get("motion_noise", 0.0) > 0)

    columns = [
        Column("method", method_key),
        Column("motion noise", lambda r: f"{r.get('motion_noise', 0.0):g}"),
        Column("landmarks", "landmarks"),
        Column("reward (ours)", lambda r: f"{r['reward_mean']:.2f} ± {r['reward_std']:.2f}"),
        Column("MAE (ours)", "mae", ".3f"),
        *extra_columns,
        Column("paper: reward, MAE", paper),
    ]
    return markdown_table(columns, rows)


def save_trajectory_figure(
    path: str | Path, results: Sequence[EpisodeResult], task: TaskConfig, title: str, columns: int = 3
) -> None:
    """A row of Fig. 3-style panels of the first ``columns`` episodes, saved as PNG atomically."""
    import matplotlib.pyplot as plt

    from sim.render2d import draw_scene

    shown = list(results)[:columns]
    fig, axes = plt.subplots(1, len(shown), figsize=(3.6 * len(shown), 3.8), squeeze=False)
    for k, (ax, r) in enumerate(zip(axes[0], shown, strict=True)):
        draw_scene(
            ax,
            r.landmarks,
            r.mean,
            r.information,
            r.trajectory,
            task.sensor,
            task.bound,
            title=f"episode {k}: reward {r.reward:.1f}, MAE {r.mae:.2f}",
        )
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
