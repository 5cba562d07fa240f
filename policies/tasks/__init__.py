"""The tasks the training loop trains, as plugins: each owns its options, flags, identity, env and network.

The loop (:mod:`policies.training`), the run (:mod:`policies.run`), ``train.py`` and
the sweeps know a task only through :class:`Task`; a new task is one module here
with an options dataclass and a :class:`Task`, added to :data:`TASKS`.

Each task's options dataclass is frozen and names its task in the class variable
``kind``; every option a run records goes into its identity, so a resume with other
options is refused (:class:`policies.run.RunMismatch`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar, Protocol

from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from policies.settings import PPOSettings
from policies.tasks.exploration import EXPLORATION_TASK
from policies.tasks.landmark import LANDMARK_TASK

__all__ = ["TASKS", "Task", "TaskOptions", "get_task", "task_of_model"]


class TaskOptions(Protocol):
    """What a run of a task trains: a frozen dataclass with the task's ``kind`` and its ``model``."""

    kind: ClassVar[str]
    model: str


class Task(Protocol):
    """What a task supplies to training.

    Attributes:
        name: The task's name (``train.py --task``, the identity's ``kind``).
        options_type: Its options dataclass.
        models: The models it trains (``train.py --model``).
        default_model: The model when none is given.
        default_settings: The PPO settings that the command line and sweeps override.
        option_names: Its own ``train.py`` values (argparse destinations) beside the shared
            ``model`` and ``landmarks``; given for another task, they are refused.
        sweep_options: The options a sweep file may set, with their TOML types.
        flags: The ``train.py`` flag of each identity key of its own (``task.<field>``, ...).
        later_options: Identity keys added after the first runs, with the default that
            an identity without the key reads as (see :data:`policies.run.LATER_OPTIONS`).

    """

    name: str
    options_type: type
    models: tuple[str, ...]
    default_model: str
    default_settings: PPOSettings
    option_names: tuple[str, ...]
    sweep_options: Mapping[str, type | tuple[type, ...]]
    flags: Mapping[str, str]
    later_options: Mapping[str, Any]

    def add_arguments(self, parser: argparse._ArgumentGroup) -> None:
        """Add its flags (:attr:`option_names`, all default None) to ``train.py``'s parser."""

    def options(self, values: Mapping[str, Any]) -> Any:
        """Its options from ``train.py``'s values (``model``, ``landmarks``, :attr:`option_names`; None: default)."""

    def default_out(self, options: Any, seed: int) -> Path:
        """The run folder when none is given."""

    def identity(self, options: Any, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
        """What the run trains as JSON-able values (``kind`` and the later options' pruning are the run's)."""

    def manifest_fields(self, options: Any, seed: int) -> tuple[dict[str, Any], dict[str, Any]]:
        """Its manifest fields: those after ``command`` and those before ``settings``."""

    def make_env(self, options: Any, settings: PPOSettings, seed: int) -> VecEnv:
        """The monitored batched training environment, seeded with ``seed``."""

    def new_model(
        self, options: Any, env: VecEnv, settings: PPOSettings, seed: int, tensorboard_log: Path | None
    ) -> PPO:
        """An untrained PPO on ``env``."""

    def validators(self, options: Any, settings: PPOSettings) -> list[tuple[str, Callable[[PPO], dict[str, Any]]]]:
        """``(label, score(model) -> {"reward_mean", "mae", ...})`` for each validation set."""

    def callbacks(self, options: Any) -> list[BaseCallback]:
        """SB3 callbacks of its own beside the loop's (e.g. per-count advantages)."""

    def summary(self, options: Any, final: Mapping[str, Any]) -> tuple[str, str]:
        """What a complete run trained and its final scores, for ``train.py``'s closing line."""


TASKS: dict[str, Task] = {LANDMARK_TASK.name: LANDMARK_TASK, EXPLORATION_TASK.name: EXPLORATION_TASK}
"""The tasks, by name."""


def get_task(name: str) -> Task:
    """The task ``name``.

    Raises:
        ValueError: For an unknown task.

    """
    if name not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}, got {name!r}")
    return TASKS[name]


def task_of_model(model: str) -> Task:
    """The task that trains ``model``.

    Raises:
        ValueError: For a model no task trains.

    """
    for task in TASKS.values():
        if model in task.models:
            return task
    models = [m for task in TASKS.values() for m in task.models]
    raise ValueError(f"model must be one of {models}, got {model!r}")
