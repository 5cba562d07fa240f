"""The training loop: PPO with periodic validation, checkpoints that carry their own state, resume and signals.

The loop knows a task only through :class:`policies.tasks.Task` (its environment,
network, validation and callbacks) and a run through :class:`policies.run.TrainRun`;
the default settings (:class:`policies.settings.PPOSettings`) and the method are in
docs/METHOD.md §5.

What it writes into the run folder is described in :mod:`policies.run_folder`.

Checkpoints and evaluations happen at rollout boundaries (after a PPO update),
so a resumed run continues exactly where the checkpoint was taken and always ends
on the same step count. SIGINT and SIGTERM request a checkpoint and a stop at the
next environment step. Rerunning a finished run completes what a kill left
undone (final evaluation, best model, manifest).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from policies.run import FinishedModel, RunMismatch, TrainRun, git_commit, run_differences
from policies.run_folder import (
    clear_run,
    load_checkpoint,
    read_checkpoint_state,
    remove_run_temporaries,
    save_checkpoint,
    saved_steps,
    start_from,
)
from sim.io import LOCK_FILE, atomic_write_json, folder_lock, save_model

__all__ = ["RunProgress", "TrainingInterrupted", "ValidationHook", "stop_requests", "train"]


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


ValidationHook = Callable[[int, dict[str, Any]], None]
"""``on_validation(steps, score)``: called after each validation with the step count and the
score recorded in the training state (``reward_mean``, ``reward_std``, ``mae``, ...), plus
``validation_s`` and ``validation_cpu_s``, the wall and process CPU seconds that validation took."""


class RunProgress:
    """A run's training state and the actions that change it: evaluate, checkpoint, keep the best model."""

    def __init__(self, run: TrainRun, state: dict[str, Any], on_validation: ValidationHook | None = None) -> None:
        self.run = run
        self.state = state
        self.on_validation = on_validation
        self.validators = run.task.validators(run.options, run.settings)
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
        manifest = self.run.manifest_data(self.state, int(model.num_timesteps))
        atomic_write_json(self.run.manifest, manifest)
        return manifest


class EvalCheckpointCallback(BaseCallback):
    """Drives :class:`RunProgress` from SB3's loop and stops on request (SIGINT, SIGTERM)."""

    def __init__(self, progress: RunProgress, stop_requests: list[int]) -> None:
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
            callback = [EvalCheckpointCallback(progress, requests), *run.task.callbacks(run.options)]
            model.learn(
                remaining, callback=callback, reset_num_timesteps=False, progress_bar=progress_bar, tb_log_name="ppo"
            )
        if requests:
            if progress.state["steps"] != model.num_timesteps or not run.checkpoint.is_file():
                progress.checkpoint(model)
            raise TrainingInterrupted(requests[0], int(model.num_timesteps))
        return progress.finish(model)


def _start(run: TrainRun, state: dict[str, Any] | None, log_tensorboard: bool) -> tuple[PPO, RunProgress]:
    """The model and progress of ``run``: loaded from its checkpoint's ``state``, or new (None)."""
    run.out.mkdir(parents=True, exist_ok=True)
    remove_run_temporaries(run.out)
    if run.settings.torch_threads > 0:
        torch.set_num_threads(run.settings.torch_threads)
    env = run.task.make_env(run.options, run.settings, run.seed)
    # The code a run trains with is what this process loaded now, so record the commit now.
    commit = git_commit()
    if state is None:
        tb = run.out / "tb" if log_tensorboard else None
        model = run.task.new_model(run.options, env, run.settings, run.seed, tb)
        if run.init_from is not None:
            start_from(model, run.init_from)  # before clear_run: a model that does not fit loses nothing
        clear_run(run.out)
        return model, RunProgress(run, run.new_state(commit))
    model = load_checkpoint(run.checkpoint, env)
    if model.num_timesteps != state["steps"]:
        raise ValueError(f"checkpoint {run.checkpoint} is corrupt (its model and state disagree on the step count)")
    if commit != state["commit"] and commit not in state["resumed_at_commits"]:
        state["resumed_at_commits"].append(commit)
    progress = RunProgress(run, state)
    progress.restore_best(model)
    if model.num_timesteps >= run.total_steps:
        print(f"{run.out} has trained its {model.num_timesteps} steps; completing it", file=sys.stderr)
    else:
        print(f"resuming {run.out} from step {model.num_timesteps}", file=sys.stderr)
    return model, progress
