"""The joint exploration task's part of training: options, flags, environment, network and validation.

A run of this task trains the joint network (``ppo-joint``, :mod:`policies.joint_network`)
on :class:`sim.exploration_env.ExplorationVecEnv` through the same loop as the
landmark task (checkpoints, resume, manifests). Method: docs/METHOD.md §8; choices
and measured speeds: docs/EXPLORATION.md.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from policies.joint_network import POLICY, JointNetworkSettings, joint_policy_kwargs
from policies.settings import PPOSettings
from sim.exploration_env import TEST_LANDMARK_AREA, ExplorationConfig, ExplorationVecEnv, make_config

__all__ = [
    "EXPLORATION_SETTINGS",
    "EXPLORATION_TASK",
    "MODEL",
    "VALIDATION_SEED",
    "ExplorationOptions",
    "ExplorationTask",
    "validate",
]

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
spelled out so that a change of the landmark task's defaults leaves this task's alone."""


@dataclass(frozen=True)
class ExplorationOptions:
    """What an exploration-task run trains.

    Attributes:
        task: The environment's configuration.
        network: The joint network's shape.
        model: ``"ppo-joint"``, the only model of the task.

    """

    kind: ClassVar[str] = "exploration"

    task: ExplorationConfig = field(default_factory=ExplorationConfig)
    network: JointNetworkSettings = field(default_factory=JointNetworkSettings)
    model: str = MODEL

    def __post_init__(self) -> None:
        if self.model != MODEL:
            raise ValueError(f"model of the exploration task must be one of {(MODEL,)}, got {self.model!r}")
        if not isinstance(self.task, ExplorationConfig):
            raise ValueError(f"the exploration task needs an ExplorationConfig, got {type(self.task).__name__}")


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


class ExplorationTask:
    """The exploration task of :data:`policies.tasks.TASKS` (see :class:`policies.tasks.Task`)."""

    name = "exploration"
    options_type = ExplorationOptions
    models = (MODEL,)
    default_model = MODEL
    default_settings = EXPLORATION_SETTINGS
    option_names = (
        "rho",
        "tile",
        "cluster_prob",
        "cluster_size",
        "time_input",
        "conv_channels",
        "map_pool",
        "separate_extractors",
        "centre_on_agent",
    )
    sweep_options: Mapping[str, type | tuple[type, ...]] = {
        "rho": (int, float),
        "cluster_prob": (int, float),
        "cluster_size": (int, float),
        "tile": (int, float),
        "time_input": bool,
    }
    flags: Mapping[str, str] = {
        "task.n_landmarks": "--landmarks",
        "task.rho": "--rho",
        "task.map.tile": "--tile",
        "task.cluster_prob": "--cluster-prob",
        "task.cluster_size": "--cluster-size",
        "task.time_input": "--time-input",
        "network.channels": "--conv-channels",
        "network.pool": "--map-pool",
        "network.share_features_extractor": "--separate-extractors",
        "network.centre_on_agent": "--centre-on-agent",
    }
    later_options: Mapping[str, Any] = {"task.time_input": False, "network.centre_on_agent": False}

    def add_arguments(self, parser: argparse._ArgumentGroup) -> None:
        """Add the task's own flags of ``train.py`` (all default None: not given)."""
        joint, net = ExplorationConfig(), JointNetworkSettings()
        add = parser.add_argument
        add("--rho", type=float, default=None, help=f"weight ρ in [0, 1] of the landmark term (default {joint.rho})")
        add("--tile", type=float, default=None, help=f"tile side, m (default {joint.map.tile})")
        add(
            "--cluster-prob",
            type=float,
            default=None,
            help="probability that a training episode's landmarks are clustered in one square of side "
            f"--cluster-size (default {joint.cluster_prob}: the paper's uniform draw; docs/EXPLORATION.md)",
        )
        add("--cluster-size", type=float, default=None, help=f"side of that square, m (default {joint.cluster_size})")
        switch = {"action": "store_const", "const": True, "default": None}
        add(
            "--time-input",
            **switch,
            help="the observation also carries the share of the episode left (key 'time'; docs/EXPLORATION.md)",
        )
        add(
            "--conv-channels",
            type=int,
            nargs=2,
            default=None,
            help=f"channels of the map convolutions (default {net.channels})",
        )
        add("--map-pool", type=int, default=None, help=f"average pooling of the map first (default {net.pool})")
        add("--separate-extractors", **switch, help="one features extractor each for actor and critic")
        add("--centre-on-agent", **switch, help="shift the map so the agent's tile is at its centre")

    def options(self, values: Mapping[str, Any]) -> ExplorationOptions:
        """The options of ``train.py``'s values (``model``, ``landmarks`` and :attr:`option_names`; None: default).

        Raises:
            ValueError: For several landmark counts or a setting out of range (ρ outside
                [0, 1], a tile of size 0, ...).

        """
        landmarks = values.get("landmarks") or [5]
        if len(landmarks) > 1:
            raise ValueError("the exploration task trains on one landmark count, not a mix (--landmarks)")
        given = {k: values.get(k) for k in ("rho", "tile", "cluster_prob", "cluster_size")}
        config = make_config(
            n_landmarks=landmarks[0],
            time_input=bool(values.get("time_input")),
            **{k: v for k, v in given.items() if v is not None},
        )
        base = JointNetworkSettings()
        channels, pool = values.get("conv_channels"), values.get("map_pool")
        network = replace(
            base,
            channels=tuple(channels) if channels else base.channels,
            pool=base.pool if pool is None else pool,
            share_features_extractor=not values.get("separate_extractors"),
            centre_on_agent=bool(values.get("centre_on_agent")),
        )
        return ExplorationOptions(config, network, values.get("model") or MODEL)

    def default_out(self, options: ExplorationOptions, seed: int) -> Path:
        return Path("runs") / MODEL / f"rho{options.task.rho:g}" / f"seed{seed}"

    def identity(self, options: ExplorationOptions, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
        return {
            "model": options.model,
            "seed": seed,
            "task": asdict(options.task),
            "network": asdict(options.network),
            "settings": settings,
        }

    def manifest_fields(self, options: ExplorationOptions, seed: int) -> tuple[dict[str, Any], dict[str, Any]]:
        head = {"kind": self.name, "model": options.model, "seed": seed, "rho": options.task.rho}
        return head, {"task": asdict(options.task), "network": asdict(options.network)}

    def make_env(self, options: ExplorationOptions, settings: PPOSettings, seed: int) -> VecEnv:
        venv = ExplorationVecEnv(settings.n_envs, config=options.task)
        venv.seed(seed)
        return VecMonitor(venv)

    def new_model(
        self, options: ExplorationOptions, env: VecEnv, settings: PPOSettings, seed: int, tensorboard_log: Path | None
    ) -> PPO:
        return PPO(
            POLICY,
            env,
            seed=seed,
            device="cpu",
            policy_kwargs={
                **joint_policy_kwargs(options.network, options.task.map.tile),
                "log_std_init": settings.log_std_init,
            },
            tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
            verbose=0,
            **settings.ppo_kwargs(),
        )

    def validators(self, options: ExplorationOptions, settings: PPOSettings) -> list[tuple[str, Callable]]:
        """Two validation sets, both seeded with :data:`VALIDATION_SEED` (never the test layouts).

        ``train``: the run's training distribution with the paper's uniform landmarks
        (``cluster_prob = 0``); ``far``: landmarks uniform in the test layouts' area
        :data:`sim.exploration_env.TEST_LANDMARK_AREA`, far from the start. The best
        model is the one with the best mean of the two, so that the model kept is good
        where the landmarks lie far away as well as where they spread.
        """
        spread = replace(options.task, cluster_prob=0.0)
        far = replace(spread, landmark_area=TEST_LANDMARK_AREA)
        episodes = settings.eval_episodes
        return [
            ("train", lambda model: validate(model, spread, episodes)),
            ("far", lambda model: validate(model, far, episodes)),
        ]

    def callbacks(self, options: ExplorationOptions) -> list[BaseCallback]:
        return []

    def summary(self, options: ExplorationOptions, final: Mapping[str, Any]) -> tuple[str, str]:
        return f"rho={options.task.rho:g}", f"coverage {final['coverage']:.3f}, MAE {final['mae']:.3f}"


EXPLORATION_TASK = ExplorationTask()
"""The exploration task."""
