"""Drawing of the 2-D scene in the style of the paper's Fig. 3 (matplotlib, headless)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Ellipse, Rectangle

from sim.config import SensorConfig

ELLIPSE_SIGMAS = 2.0
"""Uncertainty ellipses are drawn at this many standard deviations."""


def draw_scene(
    ax: plt.Axes,
    landmarks: np.ndarray,
    mean: np.ndarray,
    info: np.ndarray,
    trajectory: Sequence[np.ndarray] | np.ndarray,
    sensor: SensorConfig,
    bound: float,
    title: str | None = None,
) -> None:
    """Draw landmarks, estimates with ellipses, the trajectory and the current FoV.

    Args:
        ax: Axes to draw on.
        landmarks: True positions (n, 2).
        mean: Estimates (n, 2).
        info: Information diagonals (n, 2); ellipse semi-axes are
            ``ELLIPSE_SIGMAS / sqrt(Y)``.
        trajectory: Agent positions so far, (k, 2), first is the start.
        sensor: Gives the FoV shape and size drawn around the current position.
        bound: Half-width of the landmark area, metres (sets the view).
        title: Optional axes title.

    """
    traj = np.asarray(trajectory, dtype=float).reshape(-1, 2)
    here = traj[-1]
    if sensor.fov_shape == "disc":
        fov = Circle(here, sensor.fov_size, color="tab:orange", alpha=0.2)
    else:
        a = sensor.fov_size
        fov = Rectangle(here - a, 2 * a, 2 * a, color="tab:orange", alpha=0.2)
    ax.add_patch(fov)
    for mu, y in zip(mean, info, strict=True):
        width, height = 2 * ELLIPSE_SIGMAS / np.sqrt(y)
        ax.add_patch(Ellipse(mu, width, height, fill=False, color="tab:green", lw=1))
    ax.scatter(landmarks[:, 0], landmarks[:, 1], c="tab:blue", s=30, label="landmark", zorder=3)
    ax.scatter(mean[:, 0], mean[:, 1], c="tab:green", marker="x", s=30, label="estimate", zorder=3)
    ax.plot(traj[:, 0], traj[:, 1], "-", c="tab:red", lw=1.5, zorder=2)
    ax.scatter(*traj[0], marker="^", c="tab:red", s=50, label="start", zorder=4)
    ax.scatter(*here, marker="s", c="tab:red", s=50, label="agent", zorder=4)
    lim = max(bound, float(np.abs(traj).max())) + sensor.fov_size
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)


def figure_to_array(fig: plt.Figure) -> np.ndarray:
    """Rasterize a matplotlib figure to an (H, W, 3) uint8 array and close it."""
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    plt.close(fig)
    return rgba[..., :3].copy()


def render_frame(size_px: int = 480, **scene: object) -> np.ndarray:
    """One square RGB frame of :func:`draw_scene` (keyword arguments as there)."""
    dpi = 100
    fig, ax = plt.subplots(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    draw_scene(ax, **scene)  # type: ignore[arg-type]
    ax.legend(loc="upper right", fontsize=6)
    fig.tight_layout()
    return figure_to_array(fig)
