"""PPO training with periodic evaluation, checkpoints that carry their own state, and resume.

The default settings (:class:`policies.settings.PPOSettings`) are the project's
fast setup: a native batched environment (:class:`sim.vec_env.LandmarkVecEnv`)
with several environments, minibatches of 256 and one torch thread (the time-to-quality sweep's choice).
``PAPER_SETTINGS`` is the paper's setup (SB3 defaults on one environment), kept
for the benchmark. The policies, PPO, seeds and the step budget are described in
docs/METHOD.md §5.

A run folder holds:

``checkpoint.zip``
    The latest model, with the training state (step count, evaluations, best
    model's step, wall time, the run's settings) inside the same zip as the
    member ``train_state.json``: one atomic file, so the model and its state are
    always written together.
``model.zip``
    The best model on the validation episodes. It is written right after the
    checkpoint that records it, and a resume rewrites it from that checkpoint if
    a kill came in between.
``manifest.json``
    Written last, when the run has reached its step budget and has been
    evaluated at its final step: the mark of a complete run.
``tb/``
    TensorBoard logs.
``.active-perception-lock``
    While a process trains in the folder: its pid, under an advisory lock
    (:func:`sim.io.folder_lock`), so a second process on the same folder is
    refused at once; a killed run's lock is taken over by the next.

Two task kinds train through this loop (:data:`TASK_KINDS`): ``landmark``
(the landmark task, ``ppo-att`` / ``ppo-mlp``) and ``exploration`` (the joint
exploration task of docs/METHOD.md §8, ``ppo-joint``, whose environment, network
and validation live in :mod:`policies.exploration_training`). A kind chooses the
environment factory, the policy and the validation; everything else (checkpoints,
resume, manifests, signals) is shared.

Checkpoints and evaluations happen at rollout boundaries (after a PPO update),
so a resumed run continues exactly where the checkpoint was taken and always ends
on the same step count. SIGINT and SIGTERM request a checkpoint and a stop at the
next environment step. Rerunning a finished run completes what a kill left
undone (final evaluation, best model, manifest).
"""

from __future__ import annotations

import contextlib
import json
import shutil
import signal
import subprocess
import sys
import threading
import time
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from policies.episodes import EpisodeSet, generate_episode_sets
from policies.networks import MODELS, policy_class, policy_kwargs
from policies.rollouts import model_actor, run_batch
from policies.settings import PAPER_SETTINGS, PPOSettings, with_overrides
from sim import observation as obs_layout
from sim.config import TaskConfig, check_non_negative_int, check_positive_int
from sim.io import (
    LOCK_FILE,
    atomic_write,
    atomic_write_json,
    folder_lock,
    read_json_file,
    remove_temporaries,
    save_model,
)
from sim.landmark_env import make_task
from sim.sensor_model import SENSOR_MODELS, make_sensor_model
from sim.vec_env import COUNT_SAMPLINGS, LandmarkVecEnv

__all__ = [
    "DEFAULT_STEPS",
    "PAPER_SETTINGS",
    "FinishedModel",
    "PPOSettings",
    "TASK_KINDS",
    "RunMismatch",
    "TaskKind",
    "TrainRun",
    "TrainingInterrupted",
    "ValidationHook",
    "export_run",
    "read_checkpoint_state",
    "train",
    "training_task",
    "with_overrides",
]

DEFAULT_STEPS = 1_000_000
"""Environment steps per model (docs/METHOD.md §5)."""

VALIDATION_SEED = 7
"""Seed of the validation layouts used to pick the best model (never the test episodes')."""

VALIDATION_NOISE_SEED = 1_000_000
"""Base seed of the validation episodes' estimate and sensor noise."""

STATE_MEMBER = "train_state.json"
"""Name of the training state inside ``checkpoint.zip`` (and beside an exported model)."""

RUN_FILES = ("manifest.json", "checkpoint.zip", "model.zip", "train_state.json", "tb")
"""What a run folder holds (``train_state.json``: beside checkpoints of older versions), in removal order."""


LATER_OPTIONS: dict[str, Any] = {
    "count_sampling": "episode",
    "advantage_norm": "batch",
    "count_input": False,
    "task.time_input": False,
    "network.centre_on_agent": False,
    "sensor_model": "paper",
}
"""Options added after the first runs, by identity key (``.`` between levels), and their defaults.
A run's identity holds one only when it differs from the default, and a missing one reads as
the default, so the runs from before each option resume unchanged."""


class RunMismatch(ValueError):
    """A resumed run was asked for other settings than its checkpoint was trained with.

    Attributes:
        differences: ``(key, checkpoint's value, requested value)`` for each
            setting that differs; keys are ``model``, ``seed``,
            ``landmark_counts``, ``task.<field>`` (``task.sensor.<field>``) and
            ``settings.<field>``; for the exploration task also ``kind`` and
            ``network.<field>`` (``task`` is then its ``ExplorationConfig``).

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


class TaskKind(Protocol):
    """What a task kind supplies to the loop: its environment, its policy and its validation."""

    models: tuple[str, ...]

    def make_env(self, run: TrainRun) -> VecEnv:
        """The monitored batched training environment of ``run``, seeded with its seed."""

    def new_model(self, run: TrainRun, env: VecEnv, tensorboard_log: Path | None) -> PPO:
        """An untrained PPO of ``run`` on ``env``."""

    def validators(self, run: TrainRun) -> list[tuple[str, Any]]:
        """``(label, score(model) -> {"reward_mean", "mae", ...})`` for each validation set."""


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped on SIGINT or SIGTERM after writing a checkpoint.

    Attributes:
        signum: The signal that stopped it.
        steps: The step count of the checkpoint written.

    """

    def __init__(self, signum: int, steps: int) -> None:
        super().__init__(f"stopped by signal {signum} at step {steps}")
        self.signum = signum
        self.steps = steps


@dataclass
class TrainRun:
    """Where one training run lives and what it is.

    Attributes:
        out: Run folder (checkpoint, best model, manifest, TensorBoard logs).
        model: ``"ppo-att"`` or ``"ppo-mlp"``.
        task: Training task (with several landmark counts: the largest count's).
        seed: Training seed.
        total_steps: Environment steps to train for (the run ends on the first
            multiple of ``settings.rollout_steps`` at or beyond it).
        settings: PPO settings.
        command: The command line that started it (for the manifest).
        landmark_counts: Landmark counts of mixed-count training (ppo-att only),
            or None for ``task.n_landmarks`` alone.
        count_sampling: How mixed-count training draws an episode's count, one of
            :data:`sim.vec_env.COUNT_SAMPLINGS` (``"episode"``, the default: uniformly;
            ``"step"``: probability ∝ 1 / horizon, the same share of steps per
            count; docs/METHOD.md §5). Part of the run's identity only when not
            ``"episode"``, so runs from before the option resume unchanged.
        advantage_norm: How advantages are normalized before each update, one of
            :data:`ADVANTAGE_NORMS` (``"batch"``, the default: SB3's per-minibatch
            normalization only; ``"count"``: first to zero mean and unit standard
            deviation within each landmark count of the rollout, mixed counts only;
            docs/METHOD.md §5). Part of the identity only when not ``"batch"``.
        count_input: The attention networks read the landmark count
            (:class:`policies.networks.AttentionNetwork`, mixed counts only;
            docs/METHOD.md §5). Part of the identity only when set.
        kind: Task kind, a key of :data:`TASK_KINDS` (``"landmark"`` or
            ``"exploration"``, whose ``task`` is a
            :class:`sim.exploration_env.ExplorationConfig` and ``model`` ``"ppo-joint"``).
        network: The exploration kind's
            :class:`policies.joint_network.JointNetworkSettings` (None: its
            defaults); unused by the landmark kind.
        sensor_model: The landmark task's sensor model (:data:`sim.sensor_model.SENSOR_MODELS`:
            ``"paper"``, the default, or the calibrated 2-D twin of a MuJoCo preset, which
            needs the camera footprint as FoV). Part of the identity only when not ``"paper"``.

    """

    out: Path
    model: str
    task: TaskConfig
    seed: int
    total_steps: int
    settings: PPOSettings = field(default_factory=PPOSettings)
    command: str = ""
    landmark_counts: tuple[int, ...] | None = None
    count_sampling: str = "episode"
    advantage_norm: str = "batch"
    count_input: bool = False
    kind: str = "landmark"
    network: Any = None
    sensor_model: str = "paper"

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.sensor_model not in SENSOR_MODELS:
            raise ValueError(f"sensor model must be one of {list(SENSOR_MODELS)}, got {self.sensor_model!r}")
        if self.sensor_model != "paper":
            if self.kind != "landmark":
                raise ValueError("a twin sensor model is for the landmark task only")
            make_sensor_model(self.sensor_model, self.task.sensor)  # the twin needs the camera footprint as FoV
        models = task_kind(self.kind).models
        if self.model not in models:
            raise ValueError(f"model of the {self.kind} task must be one of {models}, got {self.model!r}")
        if self.kind != "landmark":
            if self.landmark_counts:
                raise ValueError("several landmark counts are for the landmark task only")
            if self.network is None:
                from policies.joint_network import JointNetworkSettings

                self.network = JointNetworkSettings()
        if self.count_sampling not in COUNT_SAMPLINGS:
            raise ValueError(f"count sampling must be one of {COUNT_SAMPLINGS}, got {self.count_sampling!r}")
        if self.count_sampling != "episode" and not (self.landmark_counts and len(set(self.landmark_counts)) > 1):
            raise ValueError("count sampling other than 'episode' needs several landmark counts")
        if self.advantage_norm not in ADVANTAGE_NORMS:
            raise ValueError(f"advantage norm must be one of {ADVANTAGE_NORMS}, got {self.advantage_norm!r}")
        if self.advantage_norm != "batch" and not (self.landmark_counts and len(set(self.landmark_counts)) > 1):
            raise ValueError("advantage norm other than 'batch' needs several landmark counts")
        if self.count_input and not (self.landmark_counts and len(set(self.landmark_counts)) > 1):
            raise ValueError("count input needs several landmark counts (one count per model needs no count input)")
        if self.landmark_counts and self.model != "ppo-att":
            raise ValueError("training on several landmark counts needs the attention policy (ppo-att)")
        check_non_negative_int("seed", self.seed)
        check_positive_int("steps", self.total_steps)
        if self.landmark_counts:
            for n in self.landmark_counts:
                check_positive_int("landmark count", n)
            self.landmark_counts = tuple(self.landmark_counts)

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
        if self.kind != "landmark":
            identity = {
                "kind": self.kind,
                "model": self.model,
                "seed": self.seed,
                "task": asdict(self.task),
                "network": asdict(self.network),
                "settings": asdict(self.settings),
            }
        else:
            identity = {
                "model": self.model,
                "seed": self.seed,
                "landmark_counts": list(self.landmark_counts) if self.landmark_counts else None,
                "task": asdict(self.task),
                "settings": asdict(self.settings),
                "count_sampling": self.count_sampling,
                "advantage_norm": self.advantage_norm,
                "count_input": self.count_input,
                "sensor_model": self.sensor_model,
            }
        for key, default in LATER_OPTIONS.items():
            *parents, name = key.split(".")
            table = identity
            for part in parents:
                table = table.get(part, {})
            if name in table and table[name] == default:
                del table[name]
        return _jsonable(identity)


class LandmarkKind:
    """The landmark localization task (docs/METHOD.md §5): ``LandmarkVecEnv``, PPO-att / PPO-mlp."""

    models = MODELS

    def make_env(self, run: TrainRun) -> VecEnv:
        return make_env(run.task, run.settings, run.seed, run.landmark_counts, run.count_sampling, run.sensor_model)

    def new_model(self, run: TrainRun, env: VecEnv, tensorboard_log: Path | None) -> PPO:
        return new_model(
            run.model, env, run.settings, run.seed, tensorboard_log=tensorboard_log, count_input=run.count_input
        )

    def validators(self, run: TrainRun) -> list[tuple[str, Any]]:
        counts = run.landmark_counts or (run.task.n_landmarks,)
        tasks = [run.task.for_landmark_count(n) for n in counts] if run.landmark_counts else [run.task]
        out = []
        for t in tasks:
            episodes = validation_set(t, run.settings.eval_episodes)
            out.append((str(t.n_landmarks), lambda model, t=t, e=episodes: validate(model, t, e, run.sensor_model)))
        return out


def task_kind(name: str) -> TaskKind:
    """The task kind ``name`` (a key of :data:`TASK_KINDS`).

    Raises:
        ValueError: For an unknown kind.

    """
    if name not in TASK_KINDS:
        raise ValueError(f"task must be one of {tuple(TASK_KINDS)}, got {name!r}")
    if TASK_KINDS[name] is None:
        # Imported on first use: the exploration kind's module imports this one.
        from policies.exploration_training import EXPLORATION_KIND

        TASK_KINDS["exploration"] = EXPLORATION_KIND
    return TASK_KINDS[name]


TASK_KINDS: dict[str, TaskKind | None] = {"landmark": LandmarkKind(), "exploration": None}
"""The task kinds the loop trains (``exploration``: filled in by :func:`task_kind` on first use)."""


def _jsonable(data: Any) -> Any:
    return json.loads(json.dumps(data))


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(data, dict):
        return {prefix: data}
    flat: dict[str, Any] = {}
    for key, value in data.items():
        flat.update(_flatten(value, f"{prefix}.{key}" if prefix else key))
    return flat


def run_differences(saved: dict[str, Any], wanted: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """``(key, saved value, wanted value)`` for every setting where two :meth:`TrainRun.identity` differ."""
    a, b = {**LATER_OPTIONS, **_flatten(saved)}, {**LATER_OPTIONS, **_flatten(wanted)}  # absent: the default
    return [(k, a.get(k), b.get(k)) for k in sorted(a.keys() | b.keys()) if a.get(k) != b.get(k)]


def training_task(counts: tuple[int, ...] | list[int], **options: Any) -> TaskConfig:
    """The training task for the landmark ``counts`` (the largest count's; see :class:`TrainRun`).

    Args:
        counts: One landmark count, or several for mixed-count training.
        options: Keyword arguments of :func:`sim.landmark_env.make_task`
            (``horizon``, ``bound``, ``fov_shape``, ...); None values keep its
            defaults (the presets of docs/METHOD.md §1–3).

    Raises:
        ValueError: For an invalid option, or ``horizon``/``bound`` with several counts.

    """
    given = {k: v for k, v in options.items() if v is not None}
    if len(set(counts)) > 1 and ({"horizon", "bound"} & given.keys()):
        raise ValueError(
            "--horizon and --bound follow each count's preset (docs/METHOD.md §1–3) when training on several counts"
        )
    for n in counts:
        check_positive_int("n_landmarks", n)
    return make_task(max(counts), **given)


# -- checkpoints -------------------------------------------------------------------------
def save_checkpoint(model: PPO, path: Path, state: dict[str, Any]) -> None:
    """Save ``model`` with the training ``state`` inside, as one atomic file."""

    def write(tmp: Path) -> None:
        model.save(tmp)
        with zipfile.ZipFile(tmp, "a") as archive:
            archive.writestr(STATE_MEMBER, json.dumps(state, indent=2) + "\n")

    atomic_write(path, write, suffix=".zip")


def read_checkpoint_state(path: str | Path) -> dict[str, Any]:
    """The training state stored inside the checkpoint ``path``.

    Raises:
        ValueError: If the file is not a readable zip, holds no training state
            (an older checkpoint format) or a corrupt one; the message names the file.

    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            if STATE_MEMBER not in archive.namelist():
                raise ValueError(
                    f"checkpoint {path} holds no training state (an older format); start over with --fresh"
                )
            state = json.loads(archive.read(STATE_MEMBER).decode("utf-8"))
    except (OSError, zipfile.BadZipFile, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"checkpoint {path} is corrupt ({_one_line(exc)}); start over with --fresh") from None
    if not isinstance(state, dict) or not isinstance(state.get("steps"), int) or "run" not in state:
        raise ValueError(f"checkpoint {path} holds a corrupt training state; start over with --fresh")
    return state


def saved_steps(path: str | Path) -> int | None:
    """The step count of the SB3 model saved in ``path``, or None if it is missing or unreadable."""
    try:
        with zipfile.ZipFile(path) as archive:
            return int(json.loads(archive.read("data"))["num_timesteps"])
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return None


def load_checkpoint(path: Path, env: VecEnv) -> PPO:
    """Load the checkpoint ``path`` on ``env``.

    Raises:
        ValueError: If it cannot be loaded; the message names the file.

    """
    try:
        model = PPO.load(path, env=env, device="cpu")
    except Exception as exc:  # SB3 and torch raise many kinds on a damaged file
        raise ValueError(f"checkpoint {path} cannot be loaded ({_one_line(exc)}); start over with --fresh") from None
    model._last_obs = None  # the environment is new: learn() resets it
    return model


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def remove_run_temporaries(out: Path) -> list[Path]:
    """Delete the temporary files that killed writes left in the run folder ``out``.

    Those of :mod:`sim.io` (``.tmp-*``) and those of older versions of this
    module (``.train_state.json.<random>``, ``.checkpoint.tmp.zip``, ...).
    """
    removed = remove_temporaries(out)
    for name in RUN_FILES:
        stem = name.split(".")[0]
        for p in [*out.glob(f".{name}.*"), out / f".{stem}.tmp.zip"]:
            if p.is_file():
                p.unlink()
                removed.append(p)
    return removed


def clear_run(out: Path) -> None:
    """Remove a previous run's files from ``out``, the manifest first.

    Without its manifest the old run no longer looks complete, so a reader never
    takes a mix of the old run and the new one for a finished run.
    """
    for name in RUN_FILES:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)


# -- the loop ------------------------------------------------------------------------------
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


def make_env(
    task: TaskConfig,
    settings: PPOSettings,
    seed: int,
    landmark_counts: tuple[int, ...] | None = None,
    count_sampling: str = "episode",
    sensor_model: str = "paper",
) -> VecEnv:
    """The training environment: a monitored batched env seeded with ``seed``."""
    venv = LandmarkVecEnv(
        settings.n_envs,
        task=task,
        landmark_counts=landmark_counts,
        count_sampling=count_sampling,
        sensor_model=sensor_model,
    )
    venv.seed(seed)
    return VecMonitor(venv)


def validation_set(task: TaskConfig, n_episodes: int) -> EpisodeSet:
    """Validation layouts for ``task`` (a fixed seed, distinct from the test episodes')."""
    base = generate_episode_sets([task.n_landmarks], n_episodes, VALIDATION_SEED)[task.n_landmarks]
    return EpisodeSet(task.n_landmarks, task.horizon, task.bound, base.episodes)


def validate(model: PPO, task: TaskConfig, episodes: EpisodeSet, sensor_model: str = "paper") -> dict[str, float]:
    """Deterministic reward and MAE of ``model`` on the validation episodes (with the run's sensor model)."""
    seeds = [VALIDATION_NOISE_SEED + i for i in range(len(episodes.episodes))]
    results = run_batch(model_actor(model), task, episodes.episodes, seeds, sensor_model=sensor_model)
    return {
        "reward_mean": float(np.mean([r.reward for r in results])),
        "reward_std": float(np.std([r.reward for r in results])),
        "mae": float(np.mean([r.mae for r in results])),
    }


def new_state(run: TrainRun, commit: str) -> dict[str, Any]:
    """The training state of a run that has not started."""
    return {
        "run": run.identity(),
        "steps": 0,
        "next_eval": run.settings.eval_every,
        "next_checkpoint": run.settings.checkpoint_every,
        "wall_s": 0.0,
        "evaluations": [],
        "best_reward": None,
        "best_steps": None,
        "commit": commit,
        "resumed_at_commits": [],
    }


ValidationHook = Callable[[int, dict[str, Any]], None]
"""``on_validation(steps, score)``: called after each validation with the step count and the
score recorded in the training state (``reward_mean``, ``reward_std``, ``mae``, ...), plus
``validation_s`` and ``validation_cpu_s``, the wall and process CPU seconds that validation took."""


class Progress:
    """A run's state and the actions that change it: evaluate, checkpoint, keep the best model."""

    def __init__(self, run: TrainRun, state: dict[str, Any], on_validation: ValidationHook | None = None) -> None:
        self.run = run
        self.state = state
        self.on_validation = on_validation
        self.validators = task_kind(run.kind).validators(run)
        self._wall_base = float(state.get("wall_s", 0.0))
        self._started = time.perf_counter()

    def at_rollout_start(self, model: PPO, log: bool = True) -> None:
        """Evaluate and checkpoint if due (the model has just been updated)."""
        steps = int(model.num_timesteps)
        eval_due = steps >= self.state["next_eval"]
        if not eval_due and steps < self.state["next_checkpoint"]:
            return
        new_best = self.evaluate(model, log) if eval_due else False
        self.checkpoint(model)
        if new_best:
            save_model(model, self.run.best_model)

    def evaluate(self, model: PPO, log: bool = False) -> bool:
        """Validate ``model``, record the score; True if it is the best so far (not saved yet)."""
        wall, cpu = time.perf_counter(), time.process_time()
        scores = [check(model) for _, check in self.validators]
        score: dict[str, Any] = {k: float(np.mean([s[k] for s in scores])) for k in scores[0]}
        if len(scores) > 1:
            score["per_count"] = {label: s for (label, _), s in zip(self.validators, scores, strict=True)}
        steps = int(model.num_timesteps)
        if log:
            model.logger.record("eval/reward_mean", score["reward_mean"])
            model.logger.record("eval/mae", score["mae"])
        self.state["evaluations"].append({"steps": steps, **score})
        while self.state["next_eval"] <= steps:
            self.state["next_eval"] += self.run.settings.eval_every
        best = self.state.get("best_reward")
        new_best = best is None or score["reward_mean"] > best
        if new_best:
            self.state["best_reward"] = score["reward_mean"]
            self.state["best_steps"] = steps
        if self.on_validation is not None:
            timing = {"validation_s": time.perf_counter() - wall, "validation_cpu_s": time.process_time() - cpu}
            self.on_validation(steps, {**score, **timing})
        return new_best

    def checkpoint(self, model: PPO) -> None:
        """Write ``model`` and the state as one atomic checkpoint."""
        steps = int(model.num_timesteps)
        while self.state["next_checkpoint"] <= steps:
            self.state["next_checkpoint"] += self.run.settings.checkpoint_every
        self.state.update(steps=steps, wall_s=self._wall_base + time.perf_counter() - self._started)
        save_checkpoint(model, self.run.checkpoint, self.state)

    def restore_best(self, model: PPO) -> None:
        """Rewrite ``model.zip`` from the checkpoint if a kill came between the two writes.

        Raises:
            ValueError: If the best model is missing or foreign and cannot be restored.

        """
        best_steps = self.state.get("best_steps")
        if best_steps is None or saved_steps(self.run.best_model) == best_steps:
            return
        if best_steps == self.state["steps"] == model.num_timesteps:
            save_model(model, self.run.best_model)
            return
        raise ValueError(
            f"best model {self.run.best_model} is missing or is not the step-{best_steps} model that "
            f"{self.run.checkpoint} records; start over with --fresh"
        )

    def finish(self, model: PPO) -> dict[str, Any]:
        """Evaluate at the final step, checkpoint, keep the best model and write the manifest."""
        steps = int(model.num_timesteps)
        evaluations = self.state["evaluations"]
        if not evaluations or evaluations[-1]["steps"] != steps:
            new_best = self.evaluate(model)
            self.checkpoint(model)
            if new_best:
                save_model(model, self.run.best_model)
        elif self.state["steps"] != steps:
            self.checkpoint(model)
        self.restore_best(model)
        manifest = self.manifest(model)
        atomic_write_json(self.run.manifest, manifest)
        return manifest

    def manifest(self, model: PPO) -> dict[str, Any]:
        run, state = self.run, self.state
        if run.kind != "landmark":
            return {
                "command": run.command,
                "kind": run.kind,
                "model": run.model,
                "seed": run.seed,
                "rho": getattr(run.task, "rho", None),
                "commit": state["commit"],
                "resumed_at_commits": state.get("resumed_at_commits", []),
                "steps": int(model.num_timesteps),
                "step_budget": run.total_steps,
                "wall_time_s": round(state["wall_s"], 1),
                "task": asdict(run.task),
                "network": asdict(run.network),
                "settings": asdict(run.settings),
                "best_validation": {"steps": state.get("best_steps"), "reward_mean": state.get("best_reward")},
                "final_validation": state["evaluations"][-1],
                "torch": torch.__version__,
            }
        return {
            "command": run.command,
            "model": run.model,
            "seed": run.seed,
            "commit": state["commit"],
            "resumed_at_commits": state.get("resumed_at_commits", []),
            "steps": int(model.num_timesteps),
            "step_budget": run.total_steps,
            "wall_time_s": round(state["wall_s"], 1),
            "task": asdict(run.task),
            "landmark_counts": list(run.landmark_counts) if run.landmark_counts else None,
            **({"sensor_model": run.sensor_model} if run.sensor_model != "paper" else {}),
            **(
                {
                    "count_sampling": run.count_sampling,
                    "advantage_norm": run.advantage_norm,
                    "count_input": run.count_input,
                }
                if run.landmark_counts
                else {}
            ),
            "settings": asdict(run.settings),
            "best_validation": {"steps": state.get("best_steps"), "reward_mean": state.get("best_reward")},
            "final_validation": state["evaluations"][-1],
            "torch": torch.__version__,
        }


class EvalCheckpointCallback(BaseCallback):
    """Drives :class:`Progress` from SB3's loop and stops on request (SIGINT, SIGTERM)."""

    def __init__(self, progress: Progress, stop_requests: list[int]) -> None:
        super().__init__()
        self.progress = progress
        self.stop_requests = stop_requests
        self._rollout_start = 0

    def _on_rollout_start(self) -> None:
        self.progress.at_rollout_start(self.model)
        self._rollout_start = int(self.model.num_timesteps)

    def _on_step(self) -> bool:
        if not self.stop_requests:
            return True
        # The policy has not changed since the rollout started: checkpoint it as of then.
        self.model.num_timesteps = self._rollout_start
        self.progress.checkpoint(self.model)
        return False


ADVANTAGE_NORMS = ("batch", "count")
"""Advantage normalizations of :class:`TrainRun` (``advantage_norm``)."""


def normalize_per_group(advantages: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Advantages shifted and scaled to zero mean and unit std within each group.

    Args:
        advantages: Advantages, any shape.
        groups: Integer group of each advantage (same shape), e.g. its landmark count.

    Returns:
        The normalized advantages (same shape); a group of one sample becomes 0.

    """
    a = np.asarray(advantages, dtype=float).ravel()
    _, inverse = np.unique(np.asarray(groups).ravel(), return_inverse=True)
    n = np.bincount(inverse)
    mean = np.bincount(inverse, weights=a) / n
    var = np.bincount(inverse, weights=(a - mean[inverse]) ** 2) / n
    return ((a - mean[inverse]) / (np.sqrt(var[inverse]) + 1e-8)).reshape(np.shape(advantages))


class PerCountAdvantages(BaseCallback):
    """Normalizes each rollout's advantages within each landmark count before the update (docs/METHOD.md §5).

    The count of a sample is the number of real (information > 0) slots of its
    observation. SB3's minibatch normalization still follows; it only rescales
    what is already about zero mean and unit std.
    """

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer
        counts = obs_layout.padding_mask(obs_layout.split(buffer.observations).info).sum(axis=-1)
        buffer.advantages[...] = normalize_per_group(buffer.advantages, counts)


@contextlib.contextmanager
def stop_requests() -> Iterator[list[int]]:
    """While active, SIGINT and SIGTERM append their number to the yielded list instead of stopping.

    A second signal raises KeyboardInterrupt at once (a write it cuts short leaves
    only a temporary file, removed at the next start). Only the main thread can
    handle signals; elsewhere the list stays empty.
    """
    requests: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield requests
        return

    def handler(signum: int, frame: Any) -> None:
        if requests:
            raise KeyboardInterrupt
        print(f"signal {signum}: checkpointing and stopping at the next step (again: stop now)", file=sys.stderr)
        requests.append(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield requests
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def new_model(
    model: str,
    env: VecEnv,
    settings: PPOSettings,
    seed: int,
    tensorboard_log: str | Path | None = None,
    count_input: bool = False,
) -> PPO:
    """An untrained SB3 PPO of ``model`` (``"ppo-att"`` or ``"ppo-mlp"``) on ``env`` with ``settings``.

    ``count_input``: the attention networks read the landmark count (:func:`policies.networks.policy_kwargs`).
    """
    return PPO(
        policy_class(model),
        env,
        seed=seed,
        device="cpu",
        policy_kwargs={**policy_kwargs(model, count_input=count_input), "log_std_init": settings.log_std_init},
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        verbose=0,
        **settings.ppo_kwargs(),
    )


def train(
    run: TrainRun,
    resume: bool = True,
    progress_bar: bool = True,
    log_tensorboard: bool = True,
    on_validation: ValidationHook | None = None,
) -> dict:
    """Train ``run``, resume it from its checkpoint, or complete a finished one; returns its manifest.

    Args:
        run: The run.
        resume: Continue from ``run.checkpoint`` if one exists (a folder with a
            finished model but no checkpoint is refused); otherwise (or if there is
            none) the folder's previous run files are removed first.
        progress_bar: Show SB3's progress bar.
        log_tensorboard: Write TensorBoard logs under ``run.out / "tb"`` (new runs).
        on_validation: Called after each validation of this process (not for the
            evaluations a resumed checkpoint already holds), before the checkpoint
            that records it; e.g. a sweep reports the score to its scheduler.

    Returns:
        The manifest dictionary (also written to ``run.manifest``).

    Raises:
        RunMismatch: If ``run`` asks for other settings than its checkpoint's
            (before anything on disk changes).
        FinishedModel: If ``resume`` and the folder holds a finished model
            (``model.zip`` or ``manifest.json``) but no checkpoint: nothing changes.
        sim.io.FolderBusy: If another process is training in ``run.out`` (its lock,
            :data:`sim.io.LOCK_FILE`, is held); nothing changes.
        ValueError: If the checkpoint is corrupt (the message names it).
        TrainingInterrupted: On SIGINT or SIGTERM, after a checkpoint.

    """
    run.out.mkdir(parents=True, exist_ok=True)
    with folder_lock(run.out / LOCK_FILE, run.out, "run folder"):
        return _train_locked(run, resume, progress_bar, log_tensorboard, on_validation)


def _train_locked(
    run: TrainRun, resume: bool, progress_bar: bool, log_tensorboard: bool, on_validation: ValidationHook | None
) -> dict:
    """:func:`train`, with the run folder's lock held."""
    resuming = resume and run.checkpoint.is_file()
    if resume and not resuming and (run.best_model.is_file() or run.manifest.is_file()):
        raise FinishedModel(run.out)
    state = read_checkpoint_state(run.checkpoint) if resuming else None
    if state is not None:
        differences = run_differences(state["run"], run.identity())
        if differences:
            raise RunMismatch(run.checkpoint, differences)
    with stop_requests() as requests:
        model, progress = _start(run, state, log_tensorboard)
        progress.on_validation = on_validation
        remaining = run.total_steps - model.num_timesteps
        if remaining > 0 and not requests:
            callback: Any = EvalCheckpointCallback(progress, requests)
            if run.advantage_norm == "count":
                callback = [callback, PerCountAdvantages()]
            model.learn(
                remaining, callback=callback, reset_num_timesteps=False, progress_bar=progress_bar, tb_log_name="ppo"
            )
        if requests:
            if progress.state["steps"] != model.num_timesteps or not run.checkpoint.is_file():
                progress.checkpoint(model)
            raise TrainingInterrupted(requests[0], int(model.num_timesteps))
        return progress.finish(model)


def _start(run: TrainRun, state: dict[str, Any] | None, log_tensorboard: bool) -> tuple[PPO, Progress]:
    """The model and progress of ``run``: loaded from its checkpoint's ``state``, or new (None)."""
    run.out.mkdir(parents=True, exist_ok=True)
    remove_run_temporaries(run.out)
    if run.settings.torch_threads > 0:
        torch.set_num_threads(run.settings.torch_threads)
    kind = task_kind(run.kind)
    env = kind.make_env(run)
    # The code a run trains with is what this process loaded now, so record the commit now.
    commit = git_commit()
    if state is None:
        clear_run(run.out)
        tb = run.out / "tb" if log_tensorboard else None
        model = kind.new_model(run, env, tb)
        return model, Progress(run, new_state(run, commit))
    model = load_checkpoint(run.checkpoint, env)
    if model.num_timesteps != state["steps"]:
        raise ValueError(f"checkpoint {run.checkpoint} is corrupt (its model and state disagree on the step count)")
    if commit != state["commit"] and commit not in state["resumed_at_commits"]:
        state["resumed_at_commits"].append(commit)
    progress = Progress(run, state)
    progress.restore_best(model)
    if model.num_timesteps >= run.total_steps:
        print(f"{run.out} has trained its {model.num_timesteps} steps; completing it", file=sys.stderr)
    else:
        print(f"resuming {run.out} from step {model.num_timesteps}", file=sys.stderr)
    return model, progress


# -- distribution --------------------------------------------------------------------------
def export_policy(checkpoint: Path, dest: Path) -> None:
    """Copy a trained model for distribution, without its optimizer moments and last observations.

    The Adam moments are only needed to continue training and triple the size of
    a checkpoint; so are the last rollout's observations. The exported file loads
    with plain ``PPO.load`` and acts identically. Written atomically.
    """
    model = PPO.load(checkpoint, device="cpu")
    # The last rollout's observations are saved with a model and only seed further training;
    # for the exploration task (64 maps of 1800 values) they are most of the file.
    model._last_obs = None
    model._last_original_obs = None
    policy = model.policy
    policy.optimizer = policy.optimizer_class(policy.parameters(), lr=model.lr_schedule(1), **policy.optimizer_kwargs)
    dest.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, dest)


def export_run(out: Path, dest: Path) -> dict[str, Any]:
    """Export the best model of the complete run in ``out`` to ``dest`` (a ``model.zip`` path).

    Beside it go ``train_state.json`` (the run's evaluations) and, last, its
    ``manifest.json`` with ``exported_from`` added; each is written atomically,
    so a destination with a manifest is complete.

    Returns:
        The exported manifest.

    Raises:
        ValueError: If the run is not complete.

    """
    manifest_path = out / "manifest.json"
    if not manifest_path.is_file():
        raise ValueError(f"run {out} is not complete (no manifest.json); rerun its training to complete it")
    manifest = read_json_file(manifest_path, "manifest")
    state = read_checkpoint_state(out / "checkpoint.zip")
    export_policy(out / "model.zip", dest)
    atomic_write_json(dest.with_name(STATE_MEMBER), state)
    manifest["exported_from"] = str(out / "model.zip")
    atomic_write_json(dest.with_name("manifest.json"), manifest)
    return manifest
