"""The joint exploration experiment (paper Sec. IV-D, Fig. 5): test layouts, evaluation, figures.

Every method runs the same fixed test layouts (landmarks in [20, 25]², agent start,
obstacles) at each ρ; episode i always uses the noise seed ``EVAL_SEED + i``. Per method
and ρ: coverage over time, final map error, landmark MAE, the joint reward and both of
its (unweighted) terms. Method: docs/METHOD.md §8; choices: docs/EXPLORATION.md.

Why one module: the test layouts, the evaluation and the figures are one experiment's
steps over the same records, which the exploration command (``exploration_eval``) reads from here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from policies.episodes import EVAL_SEED, protocol_chunks
from policies.exploration_baselines import BASELINES, EnvActor, make_baseline, model_env_actor
from policies.rollouts import inference_threads
from sim.exploration import sample_obstacles
from sim.exploration_env import (
    TEST_LANDMARK_AREA,
    ExplorationConfig,
    ExplorationVecEnv,
    map_metrics,
    observation_space,
    parse_reset_options,
)
from sim.io import atomic_write_json, atomic_write_text, read_json_file, save_figure
from sim.markdown import key_columns, markdown_table

LAYOUT_SEED = 2023
"""Seed of the committed test layouts (policies/pretrained/exploration_episodes.json)."""

LAYOUT_COMMAND = "python scripts/make_exploration_episodes.py --out policies/pretrained/exploration_episodes.json"
"""The command that wrote the committed test layouts."""

EPISODES_FILE = Path(__file__).resolve().parent.parent / "pretrained" / "exploration_episodes.json"
"""The committed test layouts."""

SNAPSHOT_STEPS = (0, 5, 10, 15)
"""Time steps of the Fig. 5-style snapshots."""

PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"
"""Where the committed joint policies live: ``ppo-joint-rho<RHO>/seed<S>/model.zip``."""

SEEDS = (0, 10, 100)
"""Training seeds of the committed joint policies (as the landmark task's, docs/METHOD.md §5)."""

RHOS = (0.2, 1.0)
"""The paper's two weights: exploration-exploitation and exploitation."""


# -- layouts -------------------------------------------------------------------------------------
def generate_layouts(n_episodes: int = 30, seed: int = LAYOUT_SEED, config: ExplorationConfig | None = None) -> dict:
    """Test layouts: landmarks uniform in [20, 25]², start uniform in the start area, obstacles.

    Drawn from ``numpy.random.default_rng(seed)`` per episode in the order landmarks,
    agent, obstacles (the training distribution of :func:`sim.exploration.sample_obstacles`).
    """
    config = config or ExplorationConfig()
    rng = np.random.default_rng(seed)
    episodes = []
    for _ in range(n_episodes):
        landmarks = rng.uniform(*TEST_LANDMARK_AREA, size=(config.n_landmarks, 2))
        agent = rng.uniform(*config.agent_area, size=2)
        obstacles = sample_obstacles(rng, config.map)
        episodes.append(
            {
                "landmarks": np.round(landmarks, 4).tolist(),
                "agent": np.round(agent, 4).tolist(),
                "obstacles": obstacles.tolist(),
            }
        )
    return {
        "task": "JointExploration2D-v0",
        "seed": seed,
        "command": LAYOUT_COMMAND,
        "n_landmarks": config.n_landmarks,
        "horizon": config.horizon,
        "landmark_area": list(TEST_LANDMARK_AREA),
        "area": config.map.size,
        "episodes": episodes,
    }


LAYOUT_TASK_KEYS = ("n_landmarks", "horizon", "area")
"""Keys of a layout file that describe its task; each, if present, must be the evaluated task's."""


def load_layouts(path: str | Path, config: ExplorationConfig | None = None) -> list[dict[str, Any]]:
    """The episodes of a layout file, each checked as ``reset`` checks it (one error naming file and episode).

    The file's ``n_landmarks``, ``horizon`` and ``area`` (map side, metres), where given,
    must equal the task's (``config``, default :class:`ExplorationConfig`): the policies
    are trained for that task, so a different one is refused rather than ignored.
    Coordinates must be real numbers (no strings or booleans), the landmarks and the
    agent inside the map, the obstacles rectangles inside it
    (:func:`sim.exploration_env.parse_reset_options`).

    Raises:
        ValueError: If the file is not a layout document or an episode is malformed.

    """
    config = config or ExplorationConfig()
    doc = read_json_file(path, "exploration episode file")
    if not isinstance(doc, dict) or not isinstance(doc.get("episodes"), list) or not doc["episodes"]:
        raise ValueError(f"exploration episode file {path} needs a non-empty 'episodes' list")
    task = {"n_landmarks": config.n_landmarks, "horizon": config.horizon, "area": config.map.size}
    for key in LAYOUT_TASK_KEYS:
        value = doc.get(key, task[key])
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != task[key]:
            raise ValueError(
                f"exploration episode file {path}: {key!r} is {value!r}, but the task has {task[key]!r} "
                f"(JointExploration2D-v0; layouts for another task cannot be evaluated)"
            )
    episodes = []
    for i, ep in enumerate(doc["episodes"]):
        where = f"episodes[{i}]"
        if not isinstance(ep, dict) or not {"landmarks", "agent"} <= set(ep):
            raise ValueError(f"{path}: {where} needs 'landmarks' and 'agent' (and optionally 'obstacles')")
        options = {k: ep[k] for k in ("landmarks", "agent", "obstacles") if k in ep}
        try:
            fixed = parse_reset_options(options, config, where)
        except ValueError as exc:
            raise ValueError(f"exploration episode file {path}: {exc}") from None
        episodes.append({k: v.tolist() for k, v in fixed.items()})
    return episodes


def pretrained_path(rho: float, seed: int, root: str | Path = PRETRAINED_DIR) -> Path:
    """``root/ppo-joint-rho<RHO>/seed<S>/model.zip`` (ρ written with one decimal at least: 0.2, 1.0)."""
    return Path(root) / f"ppo-joint-rho{float(rho)!r}" / f"seed{seed}" / "model.zip"


def load_joint_model(path: str | Path, config: ExplorationConfig | None = None) -> Any:
    """Load a joint exploration policy (SB3 PPO) and check it reads this task's observation.

    Raises:
        ValueError: Naming the file if it is missing, not a PPO zip (truncated, foreign)
            or a policy of another task.

    """
    from policies.checkpoints import load_ppo

    model = load_ppo(path, "train one with scripts/train_exploration.py")
    spaces = getattr(model.observation_space, "spaces", None)
    # The time input is optional: a model with it gets it whatever the env's setting (model_env_actor).
    wanted = observation_space(replace(config or ExplorationConfig(), time_input=False)).spaces
    if (
        spaces is None
        or set(spaces) - {"time"} != set(wanted)
        or any(spaces[k].shape != space.shape for k, space in wanted.items())
    ):
        shapes = {k: space.shape for k, space in wanted.items()}
        raise ValueError(f"checkpoint {path} is not a joint exploration policy of this task (observation {shapes})")
    return model


def load_pretrained(
    rhos: Sequence[float] = RHOS, seeds: Sequence[int] = SEEDS, root: str | Path = PRETRAINED_DIR
) -> dict[float, list[Any]]:
    """The committed seed models per ρ (``{rho: [models in seed order]}``), every one checked.

    Raises:
        ValueError: Naming the first seed model that is missing, has no manifest
            (``manifest.json`` beside it) or cannot be loaded as a joint policy.

    """
    from policies.checkpoints import read_manifest

    models: dict[float, list[Any]] = {}
    for rho in rhos:
        family = []
        for path in (pretrained_path(rho, s, root) for s in seeds):
            if not path.is_file():
                raise ValueError(
                    f"joint policy {path} does not exist (pass --pretrained with the folder of "
                    "ppo-joint-rho<RHO>/seed<S>/model.zip, or --no-pretrained to leave the committed policies out)"
                )
            read_manifest(path, required=True)
            family.append(load_joint_model(path))
        models[float(rho)] = family
    return models


# -- running ----------------------------------------------------------------------------------------
@dataclass
class ExplorationResult:
    """Outcome of one method at one ρ over the test layouts (arrays over episodes)."""

    method: str
    rho: float
    coverage: np.ndarray
    """Coverage over time (episodes, horizon + 1)."""
    map_error: np.ndarray
    map_error_observed: np.ndarray
    mae: np.ndarray
    reward: np.ndarray
    """Joint reward, episode sum (weighted at this ρ)."""
    reward_land: np.ndarray
    """Unweighted Σ r_land."""
    reward_map: np.ndarray
    """Unweighted Σ r_map."""
    land_steps: np.ndarray
    """Unweighted r_land of every step (episodes, horizon); sums to ``reward_land``."""
    map_steps: np.ndarray
    """Unweighted r_map of every step (episodes, horizon); sums to ``reward_map``."""
    trajectory: np.ndarray
    """Agent positions (episodes, horizon + 1, 2)."""
    snapshots: dict[int, dict[str, np.ndarray]]
    """Per snapshot step, the figure episode's map information, estimate and landmark estimates."""

    def row(self) -> dict[str, Any]:
        """The results row ``{method, rho, coverage, map_error, mae, reward_mean, ...}``."""
        return {
            "method": self.method,
            "rho": self.rho,
            "coverage": round(float(self.coverage[:, -1].mean()), 4),
            "map_error": round(float(self.map_error.mean()), 4),
            "map_error_observed": round(float(self.map_error_observed.mean()), 4),
            "mae": round(float(self.mae.mean()), 4),
            "reward_mean": round(float(self.reward.mean()), 4),
            "reward_std": round(float(self.reward.std()), 4),
            "reward_land": round(float(self.reward_land.mean()), 4),
            "reward_map": round(float(self.reward_map.mean()), 4),
            "episodes": len(self.reward),
        }


def run_layouts(
    actor: EnvActor,
    config: ExplorationConfig,
    layouts: Sequence[dict[str, Any]],
    method: str = "",
    figure_episode: int = 0,
    first: int = 0,
) -> ExplorationResult:
    """Run ``actor`` on every layout side by side (noise seed ``EVAL_SEED + first + i`` for episode i).

    ``first`` is the index of ``layouts[0]`` in the whole test set, so a seed model
    running its share of the layouts sees the noise every other method sees there.
    """
    n = len(layouts)
    venv = ExplorationVecEnv(n, config=config, auto_reset=False)
    venv._seeds = [EVAL_SEED + first + i for i in range(n)]
    venv.set_options([{k: ep[k] for k in ("landmarks", "agent", "obstacles") if k in ep} for ep in layouts])
    venv.reset()
    occupancy = venv.occupancy.copy()
    cover = [map_metrics(venv.state, occupancy)["coverage"]]
    trajectory = [venv.state.agent.copy()]
    total = np.zeros(n)
    snapshots: dict[int, dict[str, np.ndarray]] = {}

    def snap(step: int) -> None:
        if step in SNAPSHOT_STEPS:
            s = venv.state
            snapshots[step] = {
                "map_info": s.map_info[figure_episode].copy(),
                "count": s.count[figure_episode].copy(),
                "map_mean": s.map_mean[figure_episode].copy(),
                "mean": s.mean[figure_episode].copy(),
                "info": s.info[figure_episode].copy(),
            }

    land_steps, map_steps = [], []
    snap(0)
    for k in range(config.horizon):
        _, rewards, _, _ = venv.step(actor(venv))
        total += rewards
        land_steps.append(venv.last_r_land.copy())
        map_steps.append(venv.last_r_map.copy())
        cover.append(map_metrics(venv.state, occupancy)["coverage"])
        trajectory.append(venv.state.agent.copy())
        snap(k + 1)
    final = map_metrics(venv.state, occupancy)
    mae = np.abs(venv.landmarks - venv.state.mean).mean(axis=(-2, -1))
    return ExplorationResult(
        method=method,
        rho=config.rho,
        coverage=np.stack(cover, axis=1),
        map_error=final["map_error"],
        map_error_observed=final["map_error_observed"],
        mae=mae,
        reward=total,
        reward_land=venv.sum_land.copy(),
        reward_map=venv.sum_map.copy(),
        land_steps=np.stack(land_steps, axis=1),
        map_steps=np.stack(map_steps, axis=1),
        trajectory=np.stack(trajectory, axis=1),
        snapshots=snapshots,
    )


def run_shares(
    actors: Sequence[EnvActor],
    config: ExplorationConfig,
    layouts: Sequence[dict[str, Any]],
    method: str = "",
    figure_episode: int = 0,
) -> ExplorationResult:
    """The landmark protocol's shares: actor i (seed model i) runs the i-th contiguous share of the layouts.

    With three seed models and 30 layouts seed i runs layouts 10i … 10i + 9
    (:func:`policies.episodes.protocol_chunks`); the results are joined in layout
    order, the snapshots from the share holding ``figure_episode``.
    """
    parts = []
    snapshots: dict[int, dict[str, np.ndarray]] = {}
    for actor, chunk in zip(actors, protocol_chunks(len(layouts), len(actors)), strict=True):
        if not len(chunk):
            continue
        local = figure_episode - chunk.start if figure_episode in chunk else 0
        part = run_layouts(actor, config, [layouts[i] for i in chunk], method, local, first=chunk.start)
        if figure_episode in chunk:
            snapshots = part.snapshots
        parts.append(part)
    arrays = {
        f: np.concatenate([getattr(p, f) for p in parts])
        for f in (
            "coverage",
            "map_error",
            "map_error_observed",
            "mae",
            "reward",
            "reward_land",
            "reward_map",
            "land_steps",
            "map_steps",
        )
    }
    trajectory = np.concatenate([p.trajectory for p in parts])
    return ExplorationResult(method=method, rho=config.rho, trajectory=trajectory, snapshots=snapshots, **arrays)


def evaluate(
    layouts: Sequence[dict[str, Any]],
    methods: Sequence[str] = BASELINES,
    rhos: Sequence[float] = RHOS,
    models: dict[str, dict[float, Any]] | None = None,
    config: ExplorationConfig | None = None,
    seed: int = 0,
    figure_episode: int = 0,
    progress: Callable[[str], None] | None = None,
) -> list[ExplorationResult]:
    """Every baseline in ``methods`` and every model at every ρ in ``rhos``.

    Args:
        layouts: Test layouts.
        methods: Baseline names (:data:`policies.exploration_baselines.BASELINES`).
        rhos: Weights ρ.
        models: ``{name: {rho: SB3 model or [seed models]}}``: each runs at the ρ it
            was trained for; a list of seed models splits the layouts into shares
            (:func:`run_shares`).
        config: Base task (its ρ is replaced).
        seed: Seed of the random baseline.
        figure_episode: Which layout the snapshots record.
        progress: Called with a line per finished (method, ρ).

    """
    base = config or ExplorationConfig()
    results = []
    for rho in rhos:
        cfg = replace(base, rho=float(rho))
        actors: list[tuple[str, list[EnvActor]]] = [(m, [make_baseline(m, seed)]) for m in methods]
        for name, per_rho in (models or {}).items():
            if float(rho) in per_rho:
                chosen = per_rho[float(rho)]
                family = chosen if isinstance(chosen, (list, tuple)) else [chosen]
                actors.append((name, [model_env_actor(m) for m in family]))
        for name, family in actors:
            with inference_threads():  # the results do not depend on the machine's core count
                result = run_shares(family, cfg, layouts, name, figure_episode)
            results.append(result)
            if progress is not None:
                row = result.row()
                progress(f"{name} rho={rho}: coverage {row['coverage']}, reward {row['reward_mean']}, mae {row['mae']}")
    return results


# -- outputs -----------------------------------------------------------------------------------------
ROW_KEYS = ("method", "rho", "coverage", "map_error", "mae", "reward_mean", "reward_land", "reward_map", "episodes")
"""Columns of the results table (``results.md``)."""

PAIRED_KEYS = ("method", "baseline", "rho", "diff_mean", "diff_se", "wins", "losses", "episodes")
"""Columns of the paired-comparison table (:func:`paired_rows`)."""


def paired_difference(reward: np.ndarray, baseline: np.ndarray) -> dict[str, Any]:
    """Per-layout difference ``reward − baseline`` of two methods on the same layouts.

    Returns its mean, the standard error of that mean (sample std with ddof = 1 over
    √n; 0 for one layout), and on how many layouts each side scored higher. Pairing by
    layout removes the spread between layouts, which is much larger than the spread
    between methods on one layout.

    Raises:
        ValueError: If the two arrays are not the same length (not the same layouts).

    """
    reward, baseline = np.asarray(reward, dtype=float), np.asarray(baseline, dtype=float)
    if reward.shape != baseline.shape or reward.ndim != 1 or len(reward) == 0:
        raise ValueError(
            f"a paired comparison needs rewards on the same layouts, got shapes {reward.shape} and {baseline.shape}"
        )
    diff = reward - baseline
    se = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else 0.0
    return {
        "diff_mean": round(float(diff.mean()), 4),
        "diff_se": round(se, 4),
        "wins": int((diff > 0).sum()),
        "losses": int((diff < 0).sum()),
        "episodes": len(diff),
    }


def paired_rows(results: Sequence[ExplorationResult]) -> list[dict[str, Any]]:
    """Every non-baseline method (policies, reference planners) against every baseline at the same ρ.

    Rows ``{method, baseline, rho, diff_mean, diff_se, wins, losses, episodes}`` from
    :func:`paired_difference` of the joint rewards; "beats a baseline" reads as a
    positive ``diff_mean`` several ``diff_se`` above 0.
    """
    rows = []
    for r in results:
        if r.method in BASELINES:
            continue
        for b in results:
            if b.method in BASELINES and b.rho == r.rho:
                pair = {"method": r.method, "baseline": b.method, "rho": r.rho}
                rows.append({**pair, **paired_difference(r.reward, b.reward)})
    return rows


def step_rewards(result: ExplorationResult, config: ExplorationConfig) -> np.ndarray:
    """The joint reward of every step (episodes, horizon): ρ α_land r_land + (1 − ρ) α_map r_map at the result's ρ."""
    rho = result.rho
    return rho * config.alpha_land * result.land_steps + (1 - rho) * config.alpha_map * result.map_steps


def save_reward_terms_figure(results: Sequence[ExplorationResult], path: str | Path) -> None:
    """Mean unweighted r_land and r_map of every step, one line per (method, ρ), side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for r in results:
        steps = np.arange(1, r.land_steps.shape[1] + 1)
        style = "-" if r.rho < 1 else "--"
        (line,) = axes[0].plot(steps, r.land_steps.mean(axis=0), ls=style, label=f"{r.method}, ρ={r.rho:g}")
        axes[1].plot(steps, r.map_steps.mean(axis=0), ls=style, color=line.get_color())
    for ax, name in zip(axes, ("r_land (landmark log-det gain)", "r_map (map log-det gain)"), strict=True):
        ax.set_xlabel("time step")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def save_coverage_figure(results: Sequence[ExplorationResult], path: str | Path) -> None:
    """Mean coverage over time of every (method, ρ), with ±1 std bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for r in results:
        mean, std = r.coverage.mean(axis=0), r.coverage.std(axis=0)
        steps = np.arange(len(mean))
        (line,) = ax.plot(steps, mean, label=f"{r.method}, ρ={r.rho:g}", ls="-" if r.rho < 1 else "--")
        ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.12)
    ax.set_xlabel("time step")
    ax.set_ylabel("coverage (share of tiles measured)")
    ax.set_ylim(0, None)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def save_snapshot_figure(
    results: Sequence[ExplorationResult],
    layout: dict[str, Any],
    config: ExplorationConfig,
    path: str | Path,
    episode: int = 0,
) -> None:
    """Fig. 5-style snapshots: one row per result, columns at steps 0, 5, 10, 15.

    Background: log Ȳ of the tiles; true obstacles outlined; true landmarks as crosses,
    estimates as dots with 1-σ ellipses; the trajectory up to the step.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse, Rectangle

    size, side = config.map.size, config.map.side
    vmax = np.log(config.map.info_limit(config.horizon))
    fig, axes = plt.subplots(len(results), len(SNAPSHOT_STEPS), figsize=(3 * len(SNAPSHOT_STEPS), 3 * len(results)))
    axes = np.atleast_2d(axes)
    landmarks = np.asarray(layout["landmarks"], dtype=float)
    ep = episode
    for row, r in zip(axes, results, strict=True):
        for ax, step in zip(row, SNAPSHOT_STEPS, strict=True):
            snap = r.snapshots.get(step)
            if snap is None:
                ax.axis("off")
                continue
            img = np.log(snap["map_info"]).reshape(side, side)
            ax.imshow(img, origin="lower", extent=(0, size, 0, size), cmap="viridis", vmin=0, vmax=vmax)
            for x0, y0, x1, y1 in layout.get("obstacles", []):
                ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="white", lw=0.8, ls=":"))
            ax.plot(*r.trajectory[ep, : step + 1].T, "-o", color="red", ms=2, lw=1)
            ax.plot(landmarks[:, 0], landmarks[:, 1], "x", color="white", ms=5)
            for mu, info in zip(snap["mean"], snap["info"], strict=True):
                ax.add_patch(Ellipse(mu, 2 / np.sqrt(info[0]), 2 / np.sqrt(info[1]), fill=False, ec="orange", lw=0.8))
            ax.plot(snap["mean"][:, 0], snap["mean"][:, 1], ".", color="orange", ms=3)
            ax.set_xlim(0, size)
            ax.set_ylim(0, size)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{r.method}, ρ={r.rho:g}, k={step}", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def write_outputs(
    results: Sequence[ExplorationResult],
    layouts: Sequence[dict[str, Any]],
    out: Path,
    config: ExplorationConfig | None = None,
    figure_episode: int = 0,
    meta: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write results.json, results.md, coverage.png, reward_terms.png and a snapshot figure per method into ``out``.

    results.json and results.md also hold the paired comparisons of :func:`paired_rows`.
    """
    config = config or ExplorationConfig()
    rows = [r.row() for r in results]
    paired = paired_rows(results)
    doc = {
        **(meta or {}),
        "rows": rows,
        "paired": paired,
        "coverage_over_time": [
            {"method": r.method, "rho": r.rho, "mean": np.round(r.coverage.mean(axis=0), 4).tolist()} for r in results
        ],
        # Where in the episode each method earns its reward: a policy that stops measuring the
        # landmarks once the map pays more shows it here and not in the totals.
        "reward_terms_over_time": [
            {
                "method": r.method,
                "rho": r.rho,
                "land": np.round(r.land_steps.mean(axis=0), 4).tolist(),
                "map": np.round(r.map_steps.mean(axis=0), 4).tolist(),
                "reward": np.round(step_rewards(r, config).mean(axis=0), 4).tolist(),
            }
            for r in results
        ],
        "per_episode": [
            {
                "method": r.method,
                "rho": r.rho,
                "reward": np.round(r.reward, 4).tolist(),
                "coverage": np.round(r.coverage[:, -1], 4).tolist(),
                "mae": np.round(r.mae, 4).tolist(),
            }
            for r in results
        ],
    }
    atomic_write_json(out / "results.json", doc)
    table = markdown_table(key_columns(ROW_KEYS), rows)
    if paired:
        table += "\nJoint reward against each baseline, paired by layout (mean difference, its standard error):\n\n"
        table += markdown_table(key_columns(PAIRED_KEYS), paired)
    atomic_write_text(out / "results.md", table)
    save_coverage_figure(results, out / "coverage.png")
    save_reward_terms_figure(results, out / "reward_terms.png")
    for method in dict.fromkeys(r.method for r in results):
        chosen = sorted((r for r in results if r.method == method), key=lambda r: -r.rho)
        save_snapshot_figure(chosen, layouts[figure_episode], config, out / f"snapshots_{method}.png", figure_episode)
    return doc
