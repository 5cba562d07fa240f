"""Test episodes, policy loading and the SPEC §3 evaluation protocol.

An episode file (SPEC §3) holds fixed landmark layouts and agent starts per
configuration. Episode ``i`` of a configuration is always run with the seed
``EVAL_SEED + i`` (initial estimates and sensor noise), so every method and every
simulator faces exactly the same episodes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO

from sim.config import TaskConfig
from sim.io import read_json_file, save_figure
from sim.landmark_env import make_task, mean_absolute_error
from sim.observation import landmark_count, pad
from sim.vec_env import LandmarkVecEnv

EVAL_SEED = 20230529
"""Base seed of the test episodes' estimate and sensor noise (episode i uses EVAL_SEED + i)."""

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
"""Where the committed models and test episodes live."""

EPISODES_FILE = PRETRAINED_DIR / "episodes.json"
"""The committed test episodes (30 per configuration)."""

LEARNED_METHODS: tuple[str, ...] = ("ppo-att", "ppo-mlp", "ppo-att-noise", "ppo-mlp-noise", "ppo-att-prior")
"""Pretrained families evaluated per landmark count (``<root>/<method>/n<N>/seed<S>/model.zip``):
the paper's two networks, both trained with motion noise 0.2, and PPO-att trained
with one well-known landmark in half the episodes (``--high-info-prob 0.5``)."""

SEEDS: tuple[int, ...] = (0, 10, 100)
"""Training seeds of the three models per configuration (SPEC §2)."""

PAPER_TABLE: dict[tuple[str, bool], dict[int, tuple[float, float, float]]] = {
    ("iCR-landmark", False): {3: (11.93, 6.71, 0.37), 5: (20.57, 7.58, 0.34), 8: (29.18, 10.0, 0.36)},
    ("iCR-landmark", True): {3: (13.3, 5.32, 0.37), 5: (18.43, 6.48, 0.39), 8: (25.31, 7.69, 0.34)},
    ("ppo-mlp", False): {3: (16.39, 4.82, 0.34), 5: (18.97, 6.23, 0.36), 8: (16.36, 10.39, 0.37)},
    ("ppo-mlp", True): {3: (16.27, 4.9, 0.32), 5: (15.26, 6.39, 0.36), 8: (16.78, 9.64, 0.37)},
    ("ppo-att", False): {3: (18.54, 2.9, 0.29), 5: (30.27, 3.0, 0.31), 8: (38.25, 8.0, 0.35)},
    ("ppo-att", True): {3: (18.13, 3.3, 0.32), 5: (26.53, 6.17, 0.33), 8: (30.15, 11.03, 0.36)},
}
"""The paper's Table I: (method, with motion noise) -> landmarks -> (reward mean, std, MAE)."""


# -- episode files ---------------------------------------------------------------------
@dataclass(frozen=True)
class EpisodeSet:
    """The test episodes of one configuration.

    Attributes:
        n_landmarks: Landmarks per episode.
        horizon: Steps per episode.
        bound: Landmark area half-width, metres.
        episodes: ``[{"landmarks": [[x, y], ...], "agent": [x, y]}, ...]``.

    """

    n_landmarks: int
    horizon: int
    bound: float
    episodes: list[dict[str, Any]] = field(default_factory=list)

    def task(self, **overrides: Any) -> TaskConfig:
        """The :class:`TaskConfig` of this configuration (keyword overrides as in ``make_task``)."""
        return make_task(self.n_landmarks, self.horizon, self.bound, **overrides)


def _schema_error(path: Path | str, where: str, what: str) -> ValueError:
    return ValueError(
        f"{path}: {where}: {what}. Expected SPEC §3 schema "
        '{"configs": {"5": {"horizon": 15, "bound": 10, "episodes": [{"landmarks": [[x, y], ...], "agent": [x, y]}]}}}'
    )


def parse_episode_sets(data: Any, source: str = "<episodes>") -> dict[int, EpisodeSet]:
    """Validate a decoded episode document (SPEC §3 schema) into :class:`EpisodeSet` s.

    Raises:
        ValueError: Naming the first place the document breaks the schema.

    """
    if not isinstance(data, dict) or not isinstance(data.get("configs"), dict) or not data["configs"]:
        raise _schema_error(source, "top level", "needs a non-empty object under 'configs'")
    sets: dict[int, EpisodeSet] = {}
    for key, cfg in data["configs"].items():
        where = f"configs[{key!r}]"
        if not str(key).isdigit() or int(key) <= 0:
            raise _schema_error(source, where, 'keys must be positive landmark counts like "5"')
        n = int(key)
        if not isinstance(cfg, dict):
            raise _schema_error(source, where, "must be an object")
        horizon, bound, episodes = cfg.get("horizon"), cfg.get("bound"), cfg.get("episodes")
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon <= 0:
            raise _schema_error(source, where, f"'horizon' must be a positive integer, got {horizon!r}")
        if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not math.isfinite(bound) or bound <= 0:
            raise _schema_error(source, where, f"'bound' must be a positive number, got {bound!r}")
        if not isinstance(episodes, list) or not episodes:
            raise _schema_error(source, where, "'episodes' must be a non-empty list")
        clean = []
        for i, ep in enumerate(episodes):
            ew = f"{where}.episodes[{i}]"
            if not isinstance(ep, dict) or "landmarks" not in ep or "agent" not in ep:
                raise _schema_error(source, ew, "needs 'landmarks' and 'agent'")
            try:
                lm = np.asarray(ep["landmarks"], dtype=float)
                agent = np.asarray(ep["agent"], dtype=float)
            except (TypeError, ValueError) as exc:
                raise _schema_error(source, ew, f"non-numeric values ({exc})") from None
            if lm.shape != (n, 2):
                raise _schema_error(source, ew, f"'landmarks' must be {n}x2, got shape {lm.shape}")
            if agent.shape != (2,):
                raise _schema_error(source, ew, f"'agent' must be [x, y], got shape {agent.shape}")
            if not (np.all(np.isfinite(lm)) and np.all(np.isfinite(agent))):
                raise _schema_error(source, ew, "values must be finite")
            clean.append({"landmarks": lm.tolist(), "agent": agent.tolist()})
        sets[n] = EpisodeSet(n, horizon, float(bound), clean)
    return dict(sorted(sets.items()))


def load_episode_file(path: str | Path) -> dict[int, EpisodeSet]:
    """Read and validate an episode file (SPEC §3 schema).

    Raises:
        ValueError: If the file is missing, not JSON, or breaks the schema.

    """
    path = Path(path)
    return parse_episode_sets(read_json_file(path, "episode file"), str(path))


def generate_episode_sets(counts: Sequence[int], n_episodes: int, seed: int) -> dict[int, EpisodeSet]:
    """Draw test episodes with SPEC §1's distributions (one generator for all, seeded)."""
    rng = np.random.default_rng(seed)
    sets = {}
    for n in counts:
        task = TaskConfig.preset(n)
        episodes = [
            {
                "landmarks": rng.uniform(-task.bound, task.bound, (n, 2)).round(4).tolist(),
                "agent": rng.uniform(-task.agent_start_bound, task.agent_start_bound, 2).round(4).tolist(),
            }
            for _ in range(n_episodes)
        ]
        sets[n] = EpisodeSet(n, task.horizon, task.bound, episodes)
    return sets


def episode_document(sets: dict[int, EpisodeSet]) -> dict[str, Any]:
    """The JSON document of ``sets`` in the SPEC §3 schema."""
    return {
        "configs": {
            str(n): {"horizon": s.horizon, "bound": s.bound, "episodes": s.episodes} for n, s in sorted(sets.items())
        }
    }


# -- files ---------------------------------------------------------------------------------
# -- policies ----------------------------------------------------------------------------
def checkpoint_path(model: str, n_landmarks: int | str, seed: int, root: str | Path = PRETRAINED_DIR) -> Path:
    """Path of a pretrained checkpoint: ``root/<model>/n<N>/seed<S>/model.zip``.

    ``n_landmarks`` may be a label such as ``"3-5-8"`` for a model trained on a mix of counts.
    """
    return Path(root) / model / f"n{n_landmarks}" / f"seed{seed}" / "model.zip"


def load_policy(path: str | Path, observation_space: gym.spaces.Box | None = None) -> PPO:
    """Load a PPO checkpoint on the CPU, adapted to ``observation_space`` if given.

    The attention policy serves any landmark count, so its spaces are swapped to
    the episode's; the MLP policy only serves the count it was trained with.

    Raises:
        ValueError: If the checkpoint is missing or cannot serve the space.

    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {path} does not exist (train one with scripts/train.py)")
    model = PPO.load(path, device="cpu")
    if observation_space is None or observation_space.shape == model.observation_space.shape:
        return model
    trained_n = landmark_count(model.observation_space.shape[0])
    wanted_n = landmark_count(observation_space.shape[0])
    from policies.networks import AttentionPolicy

    if not isinstance(model.policy, AttentionPolicy):
        raise ValueError(
            f"checkpoint {path} is an MLP policy trained on {trained_n} landmarks; it cannot serve "
            f"{wanted_n}-landmark episodes (use an attention policy, or a checkpoint trained on {wanted_n})"
        )
    model.observation_space = observation_space
    model.policy.observation_space = observation_space
    return model


# -- running episodes ------------------------------------------------------------------------
@dataclass
class EpisodeResult:
    """Outcome of one test episode.

    Attributes:
        reward: Episode return, log det Y_T − log det Y_0.
        mae: Final mean absolute error of the estimates, metres.
        trajectory: Agent positions (horizon + 1, 2).
        landmarks: True landmarks (n, 2).
        mean: Final estimates (n, 2).
        info: Final information diagonals (n, 2).
        decision_s: Mean wall time of one decision, seconds.

    """

    reward: float
    mae: float
    trajectory: np.ndarray
    landmarks: np.ndarray
    mean: np.ndarray
    info: np.ndarray
    decision_s: float = 0.0

    def summary(self) -> dict[str, float]:
        """The per-episode record written to results files."""
        return {"reward": round(self.reward, 6), "mae": round(self.mae, 6)}


Actor = Callable[[np.ndarray], np.ndarray]
"""A batched decision rule: observations (B, D) -> actions (B, 2) in [−1, 1]."""


def pad_observations(obs: np.ndarray, n_max: int) -> np.ndarray:
    """Pad observations of n landmarks to ``n_max`` slots (see :func:`sim.observation.pad`)."""
    return pad(obs, n_max)


def model_actor(model: PPO, deterministic: bool = True) -> Actor:
    """Wrap an SB3 model as an :data:`Actor`.

    An attention model whose space has more landmark slots than the episodes
    (one trained on a mix of counts) gets its observations padded.
    """
    width = model.observation_space.shape[0]

    def act(obs: np.ndarray) -> np.ndarray:
        if obs.shape[-1] < width:
            obs = pad_observations(obs, landmark_count(width))
        return model.predict(obs, deterministic=deterministic)[0]

    return act


def run_batch(
    actor: Actor,
    task: TaskConfig,
    episodes: Sequence[dict[str, Any]],
    seeds: Sequence[int],
    info: Any = None,
) -> list[EpisodeResult]:
    """Run fixed episodes side by side in one :class:`LandmarkVecEnv`.

    Args:
        actor: Batched decision rule.
        task: The task (its horizon, FoV, motion noise, ...).
        episodes: Fixed layouts ``{"landmarks", "agent"}``.
        seeds: One seed per episode (initial estimates and noise).
        info: Optional initial information for every episode (scalar, n or n×2).

    Returns:
        One :class:`EpisodeResult` per episode, in order.

    """
    if len(seeds) != len(episodes):
        raise ValueError(f"need one seed per episode, got {len(seeds)} seeds for {len(episodes)} episodes")
    venv = LandmarkVecEnv(len(episodes), task=task, auto_reset=False)
    venv._seeds = [int(s) for s in seeds]
    options = [{"landmarks": ep["landmarks"], "agent": ep["agent"]} for ep in episodes]
    if info is not None:
        options = [{**o, "info": info} for o in options]
    venv.set_options(options)
    obs = venv.reset()
    trajectory = [venv.agent.copy()]
    total = np.zeros(len(episodes))
    spent = 0.0
    for _ in range(task.horizon):
        start = time.perf_counter()
        actions = actor(obs)
        spent += time.perf_counter() - start
        obs, rewards, _, _ = venv.step(actions)
        total += rewards
        trajectory.append(venv.agent.copy())
    traj = np.stack(trajectory, axis=1)
    mae = mean_absolute_error(venv.landmarks, venv.mean)
    # The actor decides for the whole batch at once: share its time per episode decision.
    per_decision = spent / (task.horizon * len(episodes))
    return [
        EpisodeResult(
            float(total[i]),
            float(mae[i]),
            traj[i],
            venv.landmarks[i].copy(),
            venv.mean[i].copy(),
            venv.info[i].copy(),
            per_decision,
        )
        for i in range(len(episodes))
    ]


# -- the SPEC §3 protocol -----------------------------------------------------------------
def protocol_chunks(n_episodes: int, n_models: int) -> list[range]:
    """Episodes each model runs: model i takes the i-th contiguous share (10i … 10i+9 for 30 and 3)."""
    if n_models <= 0:
        raise ValueError("need at least one model")
    edges = np.linspace(0, n_episodes, n_models + 1).round().astype(int)
    return [range(edges[i], edges[i + 1]) for i in range(n_models)]


def episode_seeds(indices: Sequence[int]) -> list[int]:
    """Noise seeds of the test episodes with these indices."""
    return [EVAL_SEED + int(i) for i in indices]


def evaluate_actors(
    actors: Sequence[Actor], episode_set: EpisodeSet, task: TaskConfig, info: Any = None
) -> list[EpisodeResult]:
    """Run the protocol: actor i runs its share of the episodes; results in episode order."""
    results: list[EpisodeResult] = []
    for actor, chunk in zip(actors, protocol_chunks(len(episode_set.episodes), len(actors)), strict=True):
        if len(chunk):
            episodes = [episode_set.episodes[i] for i in chunk]
            results.extend(run_batch(actor, task, episodes, episode_seeds(chunk), info=info))
    return results


def result_row(method: str, n_landmarks: int, motion_noise: float, results: Sequence[EpisodeResult]) -> dict:
    """One row of ``results.json``: reward mean ± std and MAE over the episodes."""
    rewards = np.array([r.reward for r in results])
    return {
        "model": method,
        "landmarks": n_landmarks,
        "motion_noise": motion_noise,
        "reward_mean": round(float(rewards.mean()), 4),
        "reward_std": round(float(rewards.std()), 4),
        "mae": round(float(np.mean([r.mae for r in results])), 4),
        "decision_ms": round(1e3 * float(np.mean([r.decision_s for r in results])), 4),
        "episodes": [r.summary() for r in results],
    }


def paper_entry(method: str, n_landmarks: int, noisy: bool) -> str:
    """The paper's Table I cell for a method, or an em dash."""
    key = {"ppo-att": "ppo-att", "ppo-mlp": "ppo-mlp", "icr": "iCR-landmark"}.get(method, method)
    cell = PAPER_TABLE.get((key, noisy), {}).get(n_landmarks)
    return f"{cell[0]:.2f} ± {cell[1]:.2f}, {cell[2]:.2f}" if cell else "—"


def markdown_table(
    rows: Sequence[dict], method_key: str = "model", extra_columns: Sequence[tuple[str, str, str]] = ()
) -> str:
    """Markdown table of result rows beside the paper's Table I values.

    Args:
        rows: Result rows (see :func:`result_row`).
        method_key: Key of the method name in a row.
        extra_columns: ``(header, row key, format spec)`` of further columns after
            the MAE, e.g. ``("decision ms", "decision_ms", ".3f")``; "—" where a row lacks the key.

    """
    extra_head = "".join(f" {header} |" for header, _, _ in extra_columns)
    lines = [
        f"| method | motion noise | landmarks | reward (ours) | MAE (ours) |{extra_head} paper: reward, MAE |",
        "| --- | --- | --- | --- | --- |" + " --- |" * len(extra_columns) + " --- |",
    ]
    for r in rows:
        noisy = r.get("motion_noise", 0.0) > 0
        extra = "".join(f" {format(r[key], spec) if key in r else '—'} |" for _, key, spec in extra_columns)
        lines.append(
            f"| {r[method_key]} | {r.get('motion_noise', 0.0):g} | {r['landmarks']} | "
            f"{r['reward_mean']:.2f} ± {r['reward_std']:.2f} | {r['mae']:.3f} |{extra} "
            f"{paper_entry(r[method_key], r['landmarks'], noisy)} |"
        )
    return "\n".join(lines) + "\n"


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
            r.info,
            r.trajectory,
            task.sensor,
            task.bound,
            title=f"episode {k}: reward {r.reward:.1f}, MAE {r.mae:.2f}",
        )
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
