"""PPO training of the joint network on ``JointExploration2D-v0`` (batched), with checkpoints and resume.

The loop mirrors :func:`policies.training.train` (and reuses its settings and helpers):
a monitored :class:`sim.exploration_env.ExplorationVecEnv`, validation on fixed layouts
every ``eval_every`` steps keeping the best model, atomic checkpoints through
:func:`sim.io.save_model`, resume from the checkpoint, and a manifest JSON with the
command, seed, git commit, steps and wall time. Method: docs/METHOD.md §8; choices:
docs/EXPLORATION.md.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor

from policies.joint_network import POLICY, joint_policy_kwargs
from policies.training import PPOSettings, git_commit
from sim.exploration_env import ExplorationConfig, ExplorationVecEnv
from sim.io import atomic_write_json, save_model

VALIDATION_SEED = 11
"""Seed of the validation episodes (layouts and noise), distinct from the test layouts'."""

EXPLORATION_SETTINGS = PPOSettings(eval_every=100_000, eval_episodes=64, checkpoint_every=50_000)
"""The landmark task's default PPO settings, validating less often (the map network is slower)."""


@dataclass
class ExplorationRun:
    """One training run of the joint network.

    Attributes:
        out: Run folder (checkpoint, best model, state, manifest).
        config: The task (ρ included).
        seed: Training seed.
        total_steps: Environment steps to train for.
        settings: PPO settings (``policies.training.PPOSettings``).
        channels: Convolution channels of the map branch.
        share_features_extractor: One pair of branches for actor and critic.
        command: The command line that started it (for the manifest).

    """

    out: Path
    config: ExplorationConfig
    seed: int
    total_steps: int
    settings: PPOSettings = field(default_factory=lambda: EXPLORATION_SETTINGS)
    channels: tuple[int, int] = (8, 16)
    share_features_extractor: bool = False
    command: str = ""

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


def make_env(config: ExplorationConfig, settings: PPOSettings, seed: int) -> VecMonitor:
    """The monitored batched training environment, seeded with ``seed``."""
    venv = ExplorationVecEnv(settings.n_envs, config=config)
    venv.seed(seed)
    return VecMonitor(venv)


def new_model(run: ExplorationRun, env: Any, tensorboard_log: Path | None = None) -> PPO:
    """An untrained PPO with the joint network on ``env``."""
    kwargs = joint_policy_kwargs(run.channels, share_features_extractor=run.share_features_extractor)
    return PPO(
        POLICY,
        env,
        seed=run.seed,
        device="cpu",
        policy_kwargs={**kwargs, "log_std_init": run.settings.log_std_init},
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        verbose=0,
        **run.settings.ppo_kwargs(),
    )


def validate(model: PPO, config: ExplorationConfig, episodes: int, seed: int = VALIDATION_SEED) -> dict[str, float]:
    """Deterministic joint reward, both unweighted terms, coverage and MAE on seeded episodes."""
    venv = ExplorationVecEnv(episodes, config=config, auto_reset=False)
    venv.seed(seed)
    obs = venv.reset()
    total = np.zeros(episodes)
    for _ in range(config.horizon):
        obs, rewards, _, infos = venv.step(model.predict(obs, deterministic=True)[0])
        total += rewards
    return {
        "reward_mean": float(total.mean()),
        "reward_land": float(venv.sum_land.mean()),
        "reward_map": float(venv.sum_map.mean()),
        "coverage": float(np.mean([i["coverage"] for i in infos])),
        "mae": float(np.mean([i["mae"] for i in infos])),
    }


class ExplorationCallback(BaseCallback):
    """Validates every ``eval_every`` steps (keeping the best model) and checkpoints atomically."""

    def __init__(self, run: ExplorationRun, state: dict[str, Any]) -> None:
        super().__init__()
        self.run = run
        self.state = state
        self._wall_base = float(state.get("wall_s", 0.0))
        self._started = time.perf_counter()
        self._next_eval = state.get("next_eval", run.settings.eval_every)
        self._next_ckpt = state.get("next_checkpoint", run.settings.checkpoint_every)

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next_eval:
            self._next_eval += self.run.settings.eval_every
            self.evaluate()
        if self.num_timesteps >= self._next_ckpt:
            self._next_ckpt += self.run.settings.checkpoint_every
            self.save_checkpoint()
        return True

    def evaluate(self) -> dict[str, float]:
        score = validate(self.model, self.run.config, self.run.settings.eval_episodes)
        for key, value in score.items():
            self.logger.record(f"eval/{key}", value)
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


def train_exploration(run: ExplorationRun, resume: bool = True, log_tensorboard: bool = False) -> dict[str, Any]:
    """Train (or resume) ``run``; returns the manifest it writes to ``run.manifest``."""
    run.out.mkdir(parents=True, exist_ok=True)
    if run.settings.torch_threads > 0:
        torch.set_num_threads(run.settings.torch_threads)
    env = make_env(run.config, run.settings, run.seed)
    if resume and run.checkpoint.is_file():
        model = PPO.load(run.checkpoint, env=env, device="cpu")
        state = json.loads(run.state_file.read_text()) if run.state_file.is_file() else {}
        state.setdefault("wall_s", 0.0)
        print(f"resuming {run.out} from step {model.num_timesteps}", file=sys.stderr)
    else:
        model = new_model(run, env, run.out / "tb" if log_tensorboard else None)
        state = {"wall_s": 0.0}
    commit = git_commit()
    state.setdefault("commit", commit)
    if commit != state["commit"]:
        state.setdefault("resumed_at_commits", []).append(commit)
    callback = ExplorationCallback(run, state)
    remaining = run.total_steps - model.num_timesteps
    try:
        if remaining > 0:
            model.learn(remaining, callback=callback, reset_num_timesteps=False, tb_log_name="ppo")
    except KeyboardInterrupt:
        callback.save_checkpoint()
        print(f"interrupted at step {model.num_timesteps}; rerun the same command to resume", file=sys.stderr)
        raise
    evaluations = state.get("evaluations", [])
    final = evaluations[-1] if evaluations and evaluations[-1]["steps"] == model.num_timesteps else callback.evaluate()
    callback.save_checkpoint()
    manifest = {
        "command": run.command,
        "model": "ppo-joint",
        "seed": run.seed,
        "rho": run.config.rho,
        "commit": state["commit"],
        "resumed_at_commits": state.get("resumed_at_commits", []),
        "steps": int(model.num_timesteps),
        "wall_time_s": round(state["wall_s"], 1),
        "steps_per_s": round(model.num_timesteps / max(state["wall_s"], 1e-9), 1),
        "config": asdict(run.config),
        "settings": asdict(run.settings),
        "channels": list(run.channels),
        "share_features_extractor": run.share_features_extractor,
        "best_validation": {"steps": state.get("best_steps"), "reward_mean": state.get("best_reward")},
        "final_validation": final,
        "torch": torch.__version__,
    }
    atomic_write_json(run.manifest, manifest)
    return manifest


def main(argv: list[str] | None = None) -> int:
    """``python -m policies.exploration_training --rho 0.2 --seed 0 --steps 1000000 --out DIR``.

    A stop-gap entry point until ``scripts/train.py`` gains the joint task; rerunning
    the same command resumes from the checkpoint.
    """
    import argparse

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--rho", type=float, default=0.2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--n-envs", type=int, default=None)
    parser.add_argument("--share-features-extractor", action="store_true")
    args = parser.parse_args(argv)
    settings = EXPLORATION_SETTINGS if args.n_envs is None else replace(EXPLORATION_SETTINGS, n_envs=args.n_envs)
    run = ExplorationRun(
        out=args.out,
        config=ExplorationConfig(rho=args.rho),
        seed=args.seed,
        total_steps=args.steps,
        settings=settings,
        share_features_extractor=args.share_features_extractor,
        command=" ".join(["python -m policies.exploration_training", *(argv or sys.argv[1:])]),
    )
    manifest = train_exploration(run)
    print(json.dumps({k: manifest[k] for k in ("steps", "wall_time_s", "steps_per_s", "final_validation")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
