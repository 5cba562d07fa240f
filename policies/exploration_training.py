"""The joint exploration task's part of the training loop: environment, network and validation.

:func:`policies.training.train` trains the joint network through the same loop as
the landmark task (checkpoints, resume, manifests): a run with ``kind="exploration"``
takes its batched environment (:class:`sim.exploration_env.ExplorationVecEnv`), its
policy (:mod:`policies.joint_network`) and its validation from
:data:`EXPLORATION_KIND` here. Method: docs/METHOD.md §8; choices and measured
speeds: docs/EXPLORATION.md.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from policies.joint_network import POLICY, joint_policy_kwargs
from policies.settings import PPOSettings
from sim.exploration_env import TEST_LANDMARK_AREA, ExplorationConfig, ExplorationVecEnv

if TYPE_CHECKING:
    from policies.training import TrainRun

__all__ = ["EXPLORATION_KIND", "EXPLORATION_SETTINGS", "MODEL", "VALIDATION_SEED", "ExplorationKind", "validate"]

MODEL = "ppo-joint"
"""The joint network's model name (the only model of the exploration task)."""

VALIDATION_SEED = 11
"""Seed of the validation episodes (layouts and noise), distinct from the test layouts'."""

EXPLORATION_SETTINGS = PPOSettings(
    n_envs=64,
    n_steps=32,
    batch_size=1024,
    n_epochs=10,
    learning_rate=2e-3,
    lr_final_fraction=1.0,
    eval_every=100_000,
    eval_episodes=64,
    checkpoint_every=50_000,
)
"""The PPO settings of the committed joint models, validating every 100k steps on 64 episodes
(a batch of 64 episodes is one vectorized rollout of the horizon). The PPO fields are
spelled out: they were the landmark task's defaults, which have since changed for that task
only (docs/SCALE_OUT.md, Time to quality)."""


def validate(model: PPO, config: ExplorationConfig, episodes: int, seed: int = VALIDATION_SEED) -> dict[str, float]:
    """Deterministic joint reward, both unweighted terms, coverage and MAE on seeded episodes.

    The episodes are drawn from the training distribution with ``seed`` (never the
    test layouts), the same every call, so the scores of a run compare.
    """
    venv = ExplorationVecEnv(episodes, config=config, auto_reset=False)
    venv.seed(seed)
    obs = venv.reset()
    total = np.zeros(episodes)
    infos: list[dict[str, Any]] = []
    for _ in range(config.horizon):
        obs, rewards, _, infos = venv.step(model.predict(obs, deterministic=True)[0])
        total += rewards
    return {
        "reward_mean": float(total.mean()),
        "reward_std": float(total.std()),
        "reward_land": float(venv.sum_land.mean()),
        "reward_map": float(venv.sum_map.mean()),
        "coverage": float(np.mean([i["coverage"] for i in infos])),
        "mae": float(np.mean([i["mae"] for i in infos])),
    }


class ExplorationKind:
    """The exploration task kind of :data:`policies.training.TASK_KINDS`."""

    models = (MODEL,)

    def make_env(self, run: TrainRun) -> VecEnv:
        venv = ExplorationVecEnv(run.settings.n_envs, config=run.task)
        venv.seed(run.seed)
        return VecMonitor(venv)

    def new_model(self, run: TrainRun, env: VecEnv, tensorboard_log: Path | None) -> PPO:
        return PPO(
            POLICY,
            env,
            seed=run.seed,
            device="cpu",
            policy_kwargs={
                **joint_policy_kwargs(run.network, run.task.map.tile),
                "log_std_init": run.settings.log_std_init,
            },
            tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
            verbose=0,
            **run.settings.ppo_kwargs(),
        )

    def validators(self, run: TrainRun) -> list[tuple[str, Any]]:
        """Two validation sets, both seeded with :data:`VALIDATION_SEED` (never the test layouts).

        ``train``: the run's training distribution with the paper's uniform landmarks
        (``cluster_prob = 0``); ``far``: landmarks uniform in the test layouts' area
        :data:`sim.exploration_env.TEST_LANDMARK_AREA`, far from the start. The best
        model is the one with the best mean of the two, so that the model kept is good
        where the landmarks lie far away as well as where they spread.
        """
        if not isinstance(run.task, ExplorationConfig):
            raise ValueError(f"the exploration task needs an ExplorationConfig, got {type(run.task).__name__}")
        spread = replace(run.task, cluster_prob=0.0)
        far = replace(spread, landmark_area=TEST_LANDMARK_AREA)
        episodes = run.settings.eval_episodes
        return [
            ("train", lambda model: validate(model, spread, episodes)),
            ("far", lambda model: validate(model, far, episodes)),
        ]


EXPLORATION_KIND = ExplorationKind()
"""The exploration task kind."""
