"""A training run: where it lives, what it trains (its identity), its manifest, and the one factory of runs.

A run is a task's options (:mod:`policies.tasks`) with a seed, a step budget, PPO
settings, a folder and the command that started it. Its identity (:meth:`TrainRun.identity`)
is stored in each checkpoint, and a resume with another identity is refused
(:class:`RunMismatch`). :func:`make_run` turns ``train.py``'s values into a run; the
command line and the sweeps both build their runs with it.

Identities of earlier runs: options added after the first runs are in
:data:`LATER_OPTIONS` with their defaults. An identity holds such an option only when
it differs from its default, and one without it reads as the default, so a checkpoint
written before the option existed still resumes, and its identity is unchanged.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from policies.settings import PPOSettings, flag_name, with_overrides
from policies.tasks import TASKS, Task, TaskOptions, get_task, task_of_model
from sim.config import check_non_negative_int, check_positive_int

__all__ = [
    "DEFAULT_STEPS",
    "LATER_OPTIONS",
    "FinishedModel",
    "RunMismatch",
    "TrainRun",
    "file_digest",
    "git_commit",
    "init_record",
    "make_run",
    "project_relative",
    "run_differences",
]

DEFAULT_STEPS = 1_000_000
"""Environment steps per model (docs/METHOD.md §5)."""

LATER_OPTIONS: dict[str, Any] = {
    "kind": "landmark",
    "init_from": None,
    **{key: value for task in TASKS.values() for key, value in task.later_options.items()},
}
"""Identity keys added after the first runs (``.`` between levels) and the default an identity
without one reads as: ``kind`` (runs from before the exploration task are landmark runs), then
``init_from`` (runs that start from a trained model's weights), then each task's
:attr:`~policies.tasks.Task.later_options`."""


class RunMismatch(ValueError):
    """A resumed run was asked for other settings than its checkpoint was trained with.

    Attributes:
        checkpoint: The checkpoint.
        differences: ``(key, checkpoint's value, requested value)`` for each setting that
            differs; keys are ``kind``, ``model``, ``seed``, ``settings.<field>`` and the
            task's own (``task.<field>``, ``landmark_counts``, ``network.<field>``, ...).

    """

    def __init__(self, checkpoint: Path, differences: list[tuple[str, Any, Any]]) -> None:
        self.checkpoint = checkpoint
        self.differences = differences
        listed = ", ".join(f"{k} (checkpoint {a!r}, now {b!r})" for k, a, b in differences)
        super().__init__(
            f"{checkpoint} was trained with other settings: {listed}; "
            "rerun with the checkpoint's settings or start over with --fresh"
        )


class FinishedModel(ValueError):
    """The run folder holds a finished model but no checkpoint to resume from (e.g. a copied pretrained model).

    Training it would start from scratch and delete that model, so a resume refuses;
    ``--fresh`` (``resume=False``) replaces it.
    """

    def __init__(self, out: Path) -> None:
        self.out = out
        super().__init__(
            f"run folder {out} holds a finished model (model.zip, manifest.json) but no checkpoint.zip to resume "
            "from; pass --fresh to train over it, or give another --out"
        )


@dataclass(frozen=True)
class TrainRun:
    """Where one training run lives and what it is.

    Attributes:
        out: Run folder (checkpoint, best model, manifest, TensorBoard logs).
        options: The task's options (:class:`policies.tasks.landmark.LandmarkOptions`, ...).
        seed: Training seed.
        total_steps: Environment steps to train for (the run ends on the first
            multiple of ``settings.rollout_steps`` at or beyond it).
        settings: PPO settings (None: the task's defaults).
        command: The command line that started it (for the manifest).
        init_from: A trained model (``model.zip`` of the same network) whose weights and
            optimizer state the run starts from instead of a fresh initialization
            (fine-tuning); None: a fresh one. Its content, not its path, is part of
            the identity.

    """

    out: Path
    options: TaskOptions
    seed: int
    total_steps: int
    settings: PPOSettings = None  # type: ignore[assignment]  # None: the task's default_settings
    command: str = ""
    init_from: Path | None = None  # a str is taken too (made a Path)

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        if self.settings is None:
            object.__setattr__(self, "settings", self.task.default_settings)
        check_non_negative_int("seed", self.seed)
        check_positive_int("steps", self.total_steps)
        if self.init_from is not None:
            object.__setattr__(self, "init_from", Path(self.init_from))
            if not self.init_from.is_file():
                raise ValueError(f"--init-from {self.init_from}: no such model file (give a model.zip)")

    @property
    def task(self) -> Task:
        """The task it trains."""
        return get_task(self.options.kind)

    @property
    def kind(self) -> str:
        return self.options.kind

    @property
    def model(self) -> str:
        return self.options.model

    @property
    def checkpoint(self) -> Path:
        return self.out / "checkpoint.zip"

    @property
    def best_model(self) -> Path:
        return self.out / "model.zip"

    @property
    def manifest(self) -> Path:
        return self.out / "manifest.json"

    @property
    def final_steps(self) -> int:
        """The step count the run ends on: ``total_steps`` rounded up to whole rollouts."""
        rollout = self.settings.rollout_steps
        return -(-self.total_steps // rollout) * rollout

    def identity(self) -> dict[str, Any]:
        """What the run trains (everything but the step budget and the command), as JSON values."""
        identity = {"kind": self.kind, **self.task.identity(self.options, self.seed, asdict(self.settings))}
        if self.init_from is not None:
            identity["init_from"] = file_digest(self.init_from)
        for key, default in LATER_OPTIONS.items():
            *parents, name = key.split(".")
            table = identity
            for part in parents:
                table = table.get(part, {})
            if name in table and table[name] == default:
                del table[name]
        return _jsonable(identity)

    def new_state(self, commit: str) -> dict[str, Any]:
        """The training state of the run before its first step, trained with the code of ``commit``."""
        return {
            "run": self.identity(),
            "steps": 0,
            "next_eval": self.settings.eval_every,
            "next_checkpoint": self.settings.checkpoint_every,
            "wall_s": 0.0,
            "evaluations": [],
            "best_reward": None,
            "best_steps": None,
            "commit": commit,
            "resumed_at_commits": [],
        }

    def manifest_data(self, state: Mapping[str, Any], steps: int) -> dict[str, Any]:
        """The manifest of the run complete at ``steps`` with the training ``state``."""
        head, body = self.task.manifest_fields(self.options, self.seed)
        return {
            "command": self.command,
            **head,
            "commit": state["commit"],
            "resumed_at_commits": state.get("resumed_at_commits", []),
            "steps": steps,
            "step_budget": self.total_steps,
            "wall_time_s": round(state["wall_s"], 1),
            **body,
            "settings": asdict(self.settings),
            "best_validation": {"steps": state.get("best_steps"), "reward_mean": state.get("best_reward")},
            "final_validation": state["evaluations"][-1],
            **({"init_from": init_record(self.init_from)} if self.init_from is not None else {}),
            "torch": torch.__version__,
        }


def make_run(
    kind: str,
    values: Mapping[str, Any],
    *,
    seed: int,
    steps: int,
    settings: Mapping[str, Any] | None = None,
    out: str | Path | None = None,
    command: str = "",
    init_from: str | Path | None = None,
) -> TrainRun:
    """The run of task ``kind`` from ``train.py``'s values: the one way a command line or a sweep builds a run.

    Args:
        kind: The task (a key of :data:`policies.tasks.TASKS`).
        values: ``model``, ``landmarks`` and the tasks' option values by argparse
            destination (None, or False for a switch: not given). Another task's option
            given is refused.
        seed: Training seed.
        steps: Environment steps to train for.
        settings: PPO settings over the task's defaults (None values: not given).
        out: Run folder (None: the task's default for these options and seed).
        command: The command line, for the manifest.
        init_from: A trained model to start from (:attr:`TrainRun.init_from`); None: fresh weights.

    Raises:
        ValueError: For another task's option or model, an option out of range (naming it),
            or an ``init_from`` that is no file.

    """
    task = get_task(kind)
    for other in TASKS.values():
        given = [flag_name(k) for k in other.option_names if other is not task and _given(values.get(k))]
        if given:
            raise ValueError(f"{', '.join(given)} are for --task {other.name} only, not --task {task.name}")
    model = values.get("model")
    if model is not None and model not in task.models:
        owner = task_of_model(model)
        raise ValueError(f"--model {model} is a model of --task {owner.name}, not of --task {task.name}")
    options = task.options(values)
    base = task.default_settings
    run_settings = with_overrides(base, **settings) if settings else base
    folder = Path(out) if out else task.default_out(options, seed)
    return TrainRun(folder, options, seed, steps, run_settings, command, init_from)


def project_relative(path: str | Path) -> Path:
    """``path`` relative to the project's root where it lies inside it, else as given.

    So commands and manifests name committed files as a checkout does, not by this machine's paths.
    """
    root = Path(__file__).resolve().parent.parent
    try:
        return Path(path).resolve().relative_to(root)
    except ValueError:
        return Path(path)


def file_digest(path: Path) -> str:
    """The SHA-256 of a file's bytes, hex."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def init_record(path: Path) -> dict[str, Any]:
    """What a manifest says of the model a run started from.

    Its path and digest and, where its ``manifest.json`` lies beside it, that model's
    command, seed and commit.
    """
    record: dict[str, Any] = {"path": str(project_relative(path)), "sha256": file_digest(path)}
    beside = Path(path).parent / "manifest.json"
    if beside.is_file():
        source = json.loads(beside.read_text())
        record["manifest"] = {k: source.get(k) for k in ("command", "seed", "commit")}
    return record


def run_differences(saved: dict[str, Any], wanted: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """``(key, saved value, wanted value)`` for every setting where two :meth:`TrainRun.identity` differ."""
    a, b = {**LATER_OPTIONS, **_flatten(saved)}, {**LATER_OPTIONS, **_flatten(wanted)}  # absent: the default
    return [(k, a.get(k), b.get(k)) for k in sorted(a.keys() | b.keys()) if a.get(k) != b.get(k)]


def git_commit() -> str:
    """The current git commit (with ``-dirty`` for local changes), or ``unknown``."""
    root = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _given(value: Any) -> bool:
    """Whether a ``train.py`` value was given: not None, and for a switch not False."""
    return value is not None and value is not False


def _jsonable(data: Any) -> Any:
    return json.loads(json.dumps(data))


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(data, dict):
        return {prefix: data}
    flat: dict[str, Any] = {}
    for key, value in data.items():
        flat.update(_flatten(value, f"{prefix}.{key}" if prefix else key))
    return flat
