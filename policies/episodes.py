"""Test episodes: the episode-file schema, drawing episodes, and the protocol's seeds and shares.

An episode file (docs/METHOD.md §6) holds fixed landmark layouts and agent starts per
configuration. Episode ``i`` of a configuration is always run with the seed
``EVAL_SEED + i`` (initial estimates and sensor noise), so every method and every
simulator faces exactly the same episodes; with several seed models, model ``k`` runs
the ``k``-th contiguous share of them (:func:`protocol_chunks`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sim.config import TaskConfig
from sim.dynamics import as_points, parse_reset_options
from sim.io import read_json_file
from sim.landmark_env import make_task

EVAL_SEED = 20230529
"""Base seed of the test episodes' estimate and sensor noise (episode i uses EVAL_SEED + i)."""

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
"""Where the committed models and test episodes live."""

EPISODES_FILE = PRETRAINED_DIR / "episodes.json"
"""The committed test episodes (30 per configuration)."""

TEST_SEED = 2023
"""Layout seed of :data:`EPISODES_FILE` (3, 5 and 8 landmarks)."""

LARGE_EPISODES_FILE = PRETRAINED_DIR / "episodes_large.json"
"""The committed test episodes of the larger presets (30 per configuration, docs/METHOD.md §6)."""

LARGE_TEST_SEED = 1216
"""Layout seed of :data:`LARGE_EPISODES_FILE`."""

LARGE_COUNTS: tuple[int, ...] = (12, 16)
"""Landmark counts of :data:`LARGE_EPISODES_FILE`."""

SCHEMA = '{"configs": {"5": {"horizon": 15, "bound": 10, "episodes": [{"landmarks": [[x, y], ...], "agent": [x, y]}]}}}'
"""The episode-file schema, as quoted in error messages."""


@dataclass(frozen=True)
class EpisodeSet:
    """The test episodes of one configuration.

    Attributes:
        n_landmarks: Landmarks per episode.
        horizon: Steps per episode.
        bound: Landmark area half-width, metres.
        episodes: ``[{"landmarks": [[x, y], ...], "agent": [x, y]}, ...]``.
        source: The file they came from, for messages.

    """

    n_landmarks: int
    horizon: int
    bound: float
    episodes: list[dict[str, Any]] = field(default_factory=list)
    source: str = field(default="<episodes>", compare=False)

    def task(self, **overrides: Any) -> TaskConfig:
        """The :class:`TaskConfig` of this configuration (keyword overrides as in ``make_task``)."""
        return make_task(self.n_landmarks, horizon=self.horizon, bound=self.bound, **overrides)

    def limited(self, limit: int | None) -> EpisodeSet:
        """The same configuration with only its first ``limit`` episodes (all for ``None``)."""
        return self if limit is None else replace(self, episodes=self.episodes[:limit])


def _schema_error(path: Path | str, where: str, what: str) -> ValueError:
    return ValueError(f"{path}: {where}: {what}. Expected episode-file schema (docs/METHOD.md §6) {SCHEMA}")


def _checked_episode(ep: Any, task: TaskConfig, source: str | Path, where: str) -> dict[str, Any]:
    """One episode as ``{"landmarks", "agent"}`` lists, checked as ``reset`` will check it for ``task``.

    Coordinates must be real numbers (no strings or booleans), finite; the agent inside the
    env's reset limit (:meth:`TaskConfig.reset_limits`), the landmarks inside the
    configuration's area [−bound, bound]² (which lies inside the env's limit).
    """
    if not isinstance(ep, dict) or "landmarks" not in ep or "agent" not in ep:
        raise _schema_error(source, where, "needs 'landmarks' and 'agent'")
    try:
        fixed = parse_reset_options({"landmarks": ep["landmarks"], "agent": ep["agent"]}, task, where)
        as_points(fixed["landmarks"], None, f"{where}['landmarks']", task.bound, "the configuration's bound")
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    return {"landmarks": fixed["landmarks"].tolist(), "agent": fixed["agent"].tolist()}


def check_episodes(episode_set: EpisodeSet, task: TaskConfig) -> None:
    """Check every episode of ``episode_set`` against the task a command runs it with.

    The file check uses the configuration's own task; a command that changes it (motion
    noise narrows the agent's reset limit) checks again before its first step.

    Raises:
        ValueError: Naming the file, the configuration and the episode.

    """
    where = f"configs[{str(episode_set.n_landmarks)!r}]"
    for i, ep in enumerate(episode_set.episodes):
        _checked_episode(ep, task, episode_set.source, f"{where}.episodes[{i}]")


def parse_episode_sets(data: Any, source: str = "<episodes>") -> dict[int, EpisodeSet]:
    """Validate a decoded episode document (docs/METHOD.md §6) into :class:`EpisodeSet` s.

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
        try:
            task = make_task(n, horizon=horizon, bound=float(bound))
        except ValueError as exc:
            raise _schema_error(source, where, str(exc)) from None
        clean = [_checked_episode(ep, task, source, f"{where}.episodes[{i}]") for i, ep in enumerate(episodes)]
        sets[n] = EpisodeSet(n, horizon, float(bound), clean, source=str(source))
    return dict(sorted(sets.items()))


def load_episode_file(path: str | Path) -> dict[int, EpisodeSet]:
    """Read and validate an episode file (docs/METHOD.md §6 schema).

    Raises:
        ValueError: If the file is missing, not JSON, or breaks the schema.

    """
    path = Path(path)
    return parse_episode_sets(read_json_file(path, "episode file"), str(path))


def select_configurations(
    sets: dict[int, EpisodeSet], counts: Sequence[int] | None, source: str | Path
) -> dict[int, EpisodeSet]:
    """The configurations ``counts`` of an episode file, in the order given (all for ``None``).

    Raises:
        ValueError: Naming the file and the counts it lacks.

    """
    if not counts:
        return sets
    missing = sorted(set(counts) - set(sets))
    if missing:
        raise ValueError(f"{source} has no configuration for {missing} landmarks; it has {sorted(sets)}")
    return {n: sets[n] for n in dict.fromkeys(counts)}


def generate_episode_sets(counts: Sequence[int], n_episodes: int, seed: int) -> dict[int, EpisodeSet]:
    """Draw test episodes with the task distributions of docs/METHOD.md §1 (one seeded generator for all)."""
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
    """The JSON document of ``sets`` in the episode-file schema."""
    return {
        "configs": {
            str(n): {"horizon": s.horizon, "bound": s.bound, "episodes": s.episodes} for n, s in sorted(sets.items())
        }
    }


def protocol_chunks(n_episodes: int, n_models: int) -> list[range]:
    """Episodes each model runs: model i takes the i-th contiguous share (10i … 10i+9 for 30 and 3)."""
    if n_models <= 0:
        raise ValueError("need at least one model")
    edges = np.linspace(0, n_episodes, n_models + 1).round().astype(int)
    return [range(edges[i], edges[i + 1]) for i in range(n_models)]


def protocol_owner(n_episodes: int, n_models: int) -> list[int]:
    """Index of the model that runs each episode under :func:`protocol_chunks`."""
    return [k for k, chunk in enumerate(protocol_chunks(n_episodes, n_models)) for _ in chunk]


def episode_seeds(indices: Sequence[int]) -> list[int]:
    """Noise seeds of the test episodes with these indices."""
    return [EVAL_SEED + int(i) for i in indices]
