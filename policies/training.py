"""PPO training with periodic evaluation, atomic checkpoints and resume.

The default settings are the project's fast setup: a native batched environment
(:class:`sim.vec_env.LandmarkVecEnv`) with several environments, larger
minibatches and one torch thread. ``PAPER_SETTINGS`` is the paper's setup (SB3
defaults on one environment), kept for the benchmark.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from policies.evaluation import EpisodeSet, generate_episode_sets, model_actor, run_batch
from policies.networks import MODELS, policy_class, policy_kwargs
from sim.config import (
    TaskConfig,
    check_fraction,
    check_non_negative,
    check_non_negative_int,
    check_positive,
    check_positive_int,
)
from sim.io import atomic_write_json, save_model
from sim.vec_env import LandmarkVecEnv

VALIDATION_SEED = 7
"""Seed of the validation layouts used to pick the best model (never the test episodes')."""

VALIDATION_NOISE_SEED = 1_000_000
"""Base seed of the validation episodes' estimate and sensor noise."""


@dataclass(frozen=True)
class PPOSettings:
    """PPO hyper-parameters and the training loop's settings.

    Attributes:
        n_envs: Environments stepped in parallel (batched).
        n_steps: Steps per environment per rollout.
        batch_size: Minibatch size, samples.
        n_epochs: Passes over each rollout.
        learning_rate: Adam step size at the start.
        lr_final_fraction: The step size decays linearly to this fraction of
            ``learning_rate`` over the run (1 keeps it constant).
        gamma: Discount factor.
        gae_lambda: GAE λ.
        clip_range: PPO ratio clip ε.
        ent_coef: Entropy bonus weight.
        vf_coef: Value loss weight.
        max_grad_norm: Gradient clipping norm.
        log_std_init: Initial log standard deviation of the Gaussian policy, in
            log units of the normalized action (0: std 1, SB3's default).
        torch_threads: torch intra-op threads (0: torch's default). Two use both
            cores of the reference machine; these small networks gain nothing
            beyond that. Run parallel trainings with one each.
        eval_every: Environment steps between validation evaluations.
        eval_episodes: Validation episodes per evaluation.
        checkpoint_every: Environment steps between atomic checkpoints.

    """

    n_envs: int = 64
    n_steps: int = 32
    batch_size: int = 1024
    n_epochs: int = 10
    learning_rate: float = 2e-3
    lr_final_fraction: float = 1.0
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = 0.0
    torch_threads: int = 2
    eval_every: int = 50_000
    eval_episodes: int = 100
    checkpoint_every: int = 50_000

    def __post_init__(self) -> None:
        for name in ("n_envs", "n_steps", "batch_size", "n_epochs", "eval_every", "eval_episodes", "checkpoint_every"):
            check_positive_int(name, getattr(self, name))
        for name in ("learning_rate", "clip_range", "vf_coef", "max_grad_norm"):
            check_positive(name, getattr(self, name))
        for name in ("lr_final_fraction", "gamma", "gae_lambda"):
            check_fraction(name, getattr(self, name))
        check_non_negative("ent_coef", self.ent_coef)
        if not (isinstance(self.log_std_init, (int, float)) and math.isfinite(self.log_std_init)):
            raise ValueError(f"log_std_init must be a finite number, got {self.log_std_init!r}")
        check_non_negative_int("torch_threads (0: torch's default)", self.torch_threads)

    def ppo_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.PPO`` for these settings."""
        return {
            "n_steps": self.n_steps,
            "batch_size": self.batch_size,
            "n_epochs": self.n_epochs,
            "learning_rate": (
                self.learning_rate
                if self.lr_final_fraction == 1.0
                else LinearSchedule(self.learning_rate, self.learning_rate * self.lr_final_fraction, 1.0)
            ),
            "gamma": self.gamma,
            "gae_lambda": self.gae_lambda,
            "clip_range": self.clip_range,
            "ent_coef": self.ent_coef,
            "vf_coef": self.vf_coef,
            "max_grad_norm": self.max_grad_norm,
        }


PAPER_SETTINGS = PPOSettings(n_envs=1, n_steps=2048, batch_size=64, n_epochs=10, learning_rate=3e-4, torch_threads=0)
"""The paper's setup: SB3's PPO defaults on one environment (torch_threads 0 = torch's default)."""


@dataclass
class TrainRun:
    """Where one training run lives and what it is.

    Attributes:
        out: Run folder (checkpoint, best model, manifest, TensorBoard logs).
        model: ``"ppo-att"`` or ``"ppo-mlp"``.
        task: Training task.
        seed: Training seed.
        total_steps: Environment steps to train for.
        settings: PPO settings.
        command: The command line that started it (for the manifest).

    """

    out: Path
    model: str
    task: TaskConfig
    seed: int
    total_steps: int
    settings: PPOSettings = field(default_factory=PPOSettings)
    command: str = ""
    landmark_counts: tuple[int, ...] | None = None

    @property
    def checkpoint(self) -> Path:
        return self.out / "checkpoint.zip"

    @property
    def best_model(self) -> Path:
        return self.out / "model.zip"

    @property
    def state_file(self) -> Path:
        return self.out / "train_state.json"

    @property
    def manifest(self) -> Path:
        return self.out / "manifest.json"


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
    task: TaskConfig, settings: PPOSettings, seed: int, landmark_counts: tuple[int, ...] | None = None
) -> VecEnv:
    """The training environment: a monitored batched env seeded with ``seed``."""
    venv = LandmarkVecEnv(settings.n_envs, task=task, landmark_counts=landmark_counts)
    venv.seed(seed)
    return VecMonitor(venv)


def validation_set(task: TaskConfig, n_episodes: int) -> EpisodeSet:
    """Validation layouts for ``task`` (a fixed seed, distinct from the test episodes')."""
    base = generate_episode_sets([task.n_landmarks], n_episodes, VALIDATION_SEED)[task.n_landmarks]
    return EpisodeSet(task.n_landmarks, task.horizon, task.bound, base.episodes)


def validate(model: PPO, task: TaskConfig, episodes: EpisodeSet) -> dict[str, float]:
    """Deterministic reward and MAE of ``model`` on the validation episodes."""
    seeds = [VALIDATION_NOISE_SEED + i for i in range(len(episodes.episodes))]
    results = run_batch(model_actor(model), task, episodes.episodes, seeds)
    return {
        "reward_mean": float(np.mean([r.reward for r in results])),
        "reward_std": float(np.std([r.reward for r in results])),
        "mae": float(np.mean([r.mae for r in results])),
    }


class EvalCheckpointCallback(BaseCallback):
    """Validates every ``eval_every`` steps (keeping the best model) and checkpoints atomically."""

    def __init__(self, run: TrainRun, state: dict[str, Any]) -> None:
        super().__init__()
        self.run = run
        self.state = state
        counts = run.landmark_counts or (run.task.n_landmarks,)
        self.tasks = [run.task.for_landmark_count(n) for n in counts] if run.landmark_counts else [run.task]
        self.episodes = [validation_set(t, run.settings.eval_episodes) for t in self.tasks]
        self._wall_base = float(state.get("wall_s", 0.0))
        self._started = time.perf_counter()
        self._next_eval = state.get("next_eval", run.settings.eval_every)
        self._next_ckpt = state.get("next_checkpoint", run.settings.checkpoint_every)

    def _on_step(self) -> bool:
        steps = self.num_timesteps
        if steps >= self._next_eval:
            self._next_eval += self.run.settings.eval_every
            self.evaluate()
        if steps >= self._next_ckpt:
            self._next_ckpt += self.run.settings.checkpoint_every
            self.save_checkpoint()
        return True

    def evaluate(self) -> dict[str, float]:
        scores = [validate(self.model, t, e) for t, e in zip(self.tasks, self.episodes, strict=True)]
        score = {k: float(np.mean([s[k] for s in scores])) for k in scores[0]}
        if len(scores) > 1:
            score["per_count"] = {str(t.n_landmarks): s for t, s in zip(self.tasks, scores, strict=True)}
        self.logger.record("eval/reward_mean", score["reward_mean"])
        self.logger.record("eval/mae", score["mae"])
        self.state.setdefault("evaluations", []).append({"steps": int(self.num_timesteps), **score})
        if score["reward_mean"] > self.state.get("best_reward", -np.inf):
            self.state["best_reward"] = score["reward_mean"]
            self.state["best_steps"] = int(self.num_timesteps)
            save_model(self.model, self.run.best_model)
        return score

    def save_checkpoint(self) -> None:
        save_model(self.model, self.run.checkpoint)
        self.state.update(
            steps=int(self.num_timesteps),
            next_eval=self._next_eval,
            next_checkpoint=self._next_ckpt,
            wall_s=self._wall_base + time.perf_counter() - self._started,
        )
        atomic_write_json(self.run.state_file, self.state)


def new_model(
    model: str, env: VecEnv, settings: PPOSettings, seed: int, tensorboard_log: str | Path | None = None
) -> PPO:
    """An untrained SB3 PPO of ``model`` (``"ppo-att"`` or ``"ppo-mlp"``) on ``env`` with ``settings``."""
    return PPO(
        policy_class(model),
        env,
        seed=seed,
        device="cpu",
        policy_kwargs={**policy_kwargs(model), "log_std_init": settings.log_std_init},
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        verbose=0,
        **settings.ppo_kwargs(),
    )


def train(run: TrainRun, resume: bool = True, progress_bar: bool = True, log_tensorboard: bool = True) -> dict:
    """Train (or resume) ``run``; returns the manifest it writes.

    Args:
        run: The run.
        resume: Continue from ``run.checkpoint`` if one exists.
        progress_bar: Show SB3's progress bar.
        log_tensorboard: Write TensorBoard logs under ``run.out / "tb"``.

    Returns:
        The manifest dictionary (also written to ``run.manifest``).

    """
    if run.model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {run.model!r}")
    if run.landmark_counts and run.model != "ppo-att":
        raise ValueError("training on several landmark counts needs the attention policy (ppo-att)")
    run.out.mkdir(parents=True, exist_ok=True)
    if run.settings.torch_threads > 0:
        torch.set_num_threads(run.settings.torch_threads)
    env = make_env(run.task, run.settings, run.seed, run.landmark_counts)
    state: dict[str, Any] = {}
    if resume and run.checkpoint.is_file():
        model = PPO.load(run.checkpoint, env=env, device="cpu")
        if run.state_file.is_file():
            state = json.loads(run.state_file.read_text())
        state["wall_s"] = state.get("wall_s", 0.0)
        print(f"resuming {run.out} from step {model.num_timesteps}", file=sys.stderr)
    else:
        model = new_model(
            run.model, env, run.settings, run.seed, tensorboard_log=run.out / "tb" if log_tensorboard else None
        )
        state = {"wall_s": 0.0}
    # The code a run trains with is what this process loaded now, so record the commit now.
    commit = git_commit()
    state.setdefault("commit", commit)
    if commit != state["commit"]:
        state.setdefault("resumed_at_commits", []).append(commit)
    callback = EvalCheckpointCallback(run, state)
    remaining = run.total_steps - model.num_timesteps
    interrupted = False
    try:
        if remaining > 0:
            model.learn(
                remaining,
                callback=CallbackList([callback]),
                reset_num_timesteps=False,
                progress_bar=progress_bar,
                tb_log_name="ppo",
            )
    except KeyboardInterrupt:
        interrupted = True
    callback.save_checkpoint()
    if interrupted:
        print(f"interrupted at step {model.num_timesteps}; rerun the same command to resume", file=sys.stderr)
        raise KeyboardInterrupt
    final = (
        callback.evaluate()
        if not state.get("evaluations") or state["evaluations"][-1]["steps"] != model.num_timesteps
        else state["evaluations"][-1]
    )
    callback.save_checkpoint()
    manifest = {
        "command": run.command,
        "model": run.model,
        "seed": run.seed,
        "commit": state["commit"],
        "resumed_at_commits": state.get("resumed_at_commits", []),
        "steps": int(model.num_timesteps),
        "wall_time_s": round(state["wall_s"], 1),
        "task": asdict(run.task),
        "landmark_counts": list(run.landmark_counts) if run.landmark_counts else None,
        "settings": asdict(run.settings),
        "best_validation": {"steps": state.get("best_steps"), "reward_mean": state.get("best_reward")},
        "final_validation": final,
        "torch": torch.__version__,
    }
    atomic_write_json(run.manifest, manifest)
    return manifest


def export_policy(checkpoint: Path, dest: Path) -> None:
    """Copy a trained model for distribution, without its optimizer moments.

    The Adam moments are only needed to continue training and triple the size of
    a checkpoint; the exported file loads with plain ``PPO.load`` and acts
    identically. Written atomically.
    """
    model = PPO.load(checkpoint, device="cpu")
    policy = model.policy
    policy.optimizer = policy.optimizer_class(policy.parameters(), lr=model.lr_schedule(1), **policy.optimizer_kwargs)
    dest.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, dest)


def with_overrides(settings: PPOSettings, **overrides: Any) -> PPOSettings:
    """``settings`` with the non-None ``overrides`` applied."""
    return replace(settings, **{k: v for k, v in overrides.items() if v is not None})
