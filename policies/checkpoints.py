"""Pretrained policies: where checkpoints live, their manifests, and loading them validated.

A family is the seed models of one method and landmark count,
``<root>/<method>/n<N>/seed<S>/model.zip`` for every seed (``<root>/<method>/seed<S>/``
for a count-agnostic family of :data:`ANY_COUNT_METHODS`), each with the
``manifest.json`` its training wrote beside it. :func:`load_family` loads and checks a
whole family before any episode runs, so a missing, truncated or foreign checkpoint or
a missing or corrupt manifest becomes one error naming the file instead of a traceback halfway
through an experiment.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3 import PPO

from policies.episodes import PRETRAINED_DIR
from sim.io import read_json_file
from sim.observation import landmark_count

ANY_COUNT_METHODS: tuple[str, ...] = ("ppo-att-any",)
"""Pretrained families of one model per seed for every landmark count
(``<root>/<method>/seed<S>/model.zip``, no count folder): PPO-att trained on 2 to 12
landmarks (docs/METHOD.md §5, mixed counts); it serves any count, also above 12."""

LEARNED_METHODS: tuple[str, ...] = (
    "ppo-att",
    "ppo-mlp",
    "ppo-att-noise",
    "ppo-mlp-noise",
    "ppo-att-prior",
    *ANY_COUNT_METHODS,
)
"""Pretrained families the experiments evaluate on each landmark count: the paper's two
networks (``<root>/<method>/n<N>/seed<S>/model.zip``, one family per count), both trained
with motion noise 0.2, PPO-att trained with one well-known landmark in half the episodes
(``--high-info-prob 0.5``), and the count-agnostic :data:`ANY_COUNT_METHODS`."""

SEEDS: tuple[int, ...] = (0, 10, 100)
"""Training seeds of the three models per configuration (docs/METHOD.md §5)."""

SENSOR_KEYS = ("fov_shape", "fov_size", "sigma", "kappa")
"""Sensor settings of a manifest that an evaluation reuses."""


class MissingCheckpointError(ValueError):
    """Some checkpoints of a family do not exist.

    Attributes:
        missing: The absent ``model.zip`` paths.

    """

    def __init__(self, missing: Sequence[Path], hint: str = "train it with scripts/train.py") -> None:
        self.missing = list(missing)
        super().__init__(f"checkpoint {self.missing[0]} does not exist ({hint})")


def checkpoint_path(model: str, n_landmarks: int | str, seed: int, root: str | Path = PRETRAINED_DIR) -> Path:
    """Path of a pretrained checkpoint: ``root/<model>/n<N>/seed<S>/model.zip``.

    ``n_landmarks`` may be a label such as ``"3-5-8"`` for a model trained on a mix of counts;
    ``model`` may be ``""`` when ``root`` is already the method's folder. A family of
    :data:`ANY_COUNT_METHODS` has no count folder: ``root/<model>/seed<S>/model.zip``
    for every ``n_landmarks``.
    """
    if model in ANY_COUNT_METHODS:
        return Path(root) / model / f"seed{seed}" / "model.zip"
    return Path(root) / model / f"n{n_landmarks}" / f"seed{seed}" / "model.zip"


def family_paths(root: str | Path, method: str, n_landmarks: int | str, seeds: Sequence[int]) -> list[Path]:
    """The checkpoint paths of a family, one per seed."""
    return [checkpoint_path(method, n_landmarks, s, root) for s in seeds]


MANIFEST_FILE = "manifest.json"
"""The file training writes beside every ``model.zip``: the task (FoV, noise) the model was trained with."""


def read_manifest(checkpoint: str | Path, required: bool = False) -> dict[str, Any]:
    """The ``manifest.json`` beside a checkpoint (``{}`` when there is none and it is not ``required``).

    A seed folder of a family must have one (:func:`load_family`): without it the
    evaluation would silently run the task's defaults (e.g. the disc FoV) instead of
    the task the model was trained on.

    Raises:
        ValueError: Naming the manifest if it is required and missing, not UTF-8 JSON,
            or its sections are not objects.

    """
    path = Path(checkpoint).with_name(MANIFEST_FILE)
    if not path.exists():
        if required:
            raise ValueError(
                f"checkpoint manifest {path} does not exist: every seed folder needs the {MANIFEST_FILE} its "
                "training wrote beside model.zip (it records the task the model was trained on)"
            )
        return {}
    data = read_json_file(path, "checkpoint manifest")
    task = data.get("task", {}) if isinstance(data, dict) else None
    if not isinstance(task, dict) or not isinstance(task.get("sensor", {}), dict):
        raise ValueError(f"checkpoint manifest {path} is not a training manifest (expected an object with 'task')")
    return data


def trained_sensor(checkpoint: str | Path) -> dict[str, Any]:
    """FoV settings a checkpoint was trained with (from its manifest; the task defaults otherwise)."""
    sensor = read_manifest(checkpoint).get("task", {}).get("sensor", {})
    return {k: sensor[k] for k in SENSOR_KEYS if k in sensor}


def trained_counts(checkpoint: str | Path) -> list[int] | None:
    """The landmark counts a mixed-count checkpoint was trained on (its manifest's), or None."""
    counts = read_manifest(checkpoint).get("landmark_counts")
    return [int(n) for n in counts] if isinstance(counts, list) and counts else None


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def load_ppo(path: str | Path, hint: str = "train one with scripts/train.py") -> PPO:
    """Load any SB3 PPO checkpoint on the CPU.

    Raises:
        ValueError: Naming the checkpoint if it is missing or is not an SB3 PPO zip (truncated, foreign).

    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {path} does not exist ({hint})")
    try:
        return PPO.load(path, device="cpu")
    except Exception as exc:  # a broken zip raises anything from BadZipFile to KeyError or pickle errors
        raise ValueError(f"checkpoint {path} cannot be loaded as a PPO model ({_one_line(exc)})") from None


def load_policy(path: str | Path, observation_space: gym.spaces.Box | None = None) -> PPO:
    """Load a PPO checkpoint on the CPU, adapted to ``observation_space`` if given.

    The attention policy serves any landmark count, so its spaces are swapped to
    the episode's; the MLP policy only serves the count it was trained with.

    Raises:
        ValueError: Naming the checkpoint if it is missing, is not an SB3 PPO zip
            (truncated, foreign) or cannot serve the space.

    """
    path = Path(path)
    model = load_ppo(path)
    try:
        trained_n = landmark_count(model.observation_space.shape[0])
    except Exception as exc:  # a PPO model of another task (e.g. the joint policy's dict observation)
        raise ValueError(f"checkpoint {path} is not a landmark policy ({_one_line(exc)})") from None
    if observation_space is None or observation_space.shape == model.observation_space.shape:
        return model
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


def load_family(
    root: str | Path,
    method: str,
    n_landmarks: int | str,
    seeds: Sequence[int],
    observation_space: gym.spaces.Box | None = None,
) -> list[PPO]:
    """Load and validate the seed models of one family, in seed order.

    Every checkpoint must exist, have a readable manifest beside it and load as a PPO
    model that serves ``observation_space``.

    Raises:
        MissingCheckpointError: If any checkpoint is absent (all of them listed).
        ValueError: Naming the first broken checkpoint or manifest.

    """
    paths = family_paths(root, method, n_landmarks, seeds)
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise MissingCheckpointError(missing)
    models = []
    for path in paths:
        read_manifest(path, required=True)
        models.append(load_policy(path, observation_space))
    return models
