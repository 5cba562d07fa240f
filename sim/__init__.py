"""Information-theoretic active landmark localization: the task, its math and its environments.

Importing ``sim`` registers ``LandmarkLocalization2D-v0`` and ``JointExploration2D-v0``
(and, when MuJoCo is available, ``LandmarkLocalizationMuJoCo-v0`` and
``JointExplorationMuJoCo-v0``) with gymnasium. All are created
under a TimeLimit at the episode's own horizon (``spec.max_episode_steps`` of the
made environment), so ``gym.make(..., horizon=500)`` runs 500 steps; episodes end
by termination at that horizon (a finite-horizon task: PPO must not bootstrap
past it).
"""

from __future__ import annotations

import importlib.util
from typing import Any

import gymnasium as gym

from sim.config import PRESETS, SensorConfig, TaskConfig

ENV_ID_2D = "LandmarkLocalization2D-v0"
ENV_ID_MUJOCO = "LandmarkLocalizationMuJoCo-v0"
ENV_ID_EXPLORATION_MUJOCO = "JointExplorationMuJoCo-v0"


def make_mujoco_time_limited(**kwargs: Any) -> gym.Env:
    """Entry point of ``LandmarkLocalizationMuJoCo-v0``: the environment under a TimeLimit at its horizon."""
    from gymnasium.wrappers import TimeLimit

    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

    env = LandmarkLocalizationMuJoCoEnv(**kwargs)
    return TimeLimit(env, max_episode_steps=env.task.horizon)


def make_exploration_mujoco_time_limited(**kwargs: Any) -> gym.Env:
    """Entry point of ``JointExplorationMuJoCo-v0``: the environment under a TimeLimit at its horizon."""
    from gymnasium.wrappers import TimeLimit

    from sim.mujoco.exploration_env import JointExplorationMuJoCoEnv

    env = JointExplorationMuJoCoEnv(**kwargs)
    return TimeLimit(env, max_episode_steps=env.config.horizon)


# No PassiveEnvChecker in gym.make: after a first reset that raised (refused options) it
# keeps no reset data and fails every later first step with a TypeError. The environments
# validate their own inputs, and the tests run gymnasium's and SB3's full check_env.
CHECKER = {"disable_env_checker": True}

if ENV_ID_2D not in gym.registry:
    gym.register(id=ENV_ID_2D, entry_point="sim.landmark_env:make_time_limited", **CHECKER)

# Guarded and lazy: registering must not import mujoco, whose OpenGL backend is chosen by
# sim.mujoco before the first import.
if importlib.util.find_spec("mujoco") is not None:
    if ENV_ID_MUJOCO not in gym.registry:
        gym.register(id=ENV_ID_MUJOCO, entry_point="sim:make_mujoco_time_limited", **CHECKER)
    if ENV_ID_EXPLORATION_MUJOCO not in gym.registry:
        gym.register(id=ENV_ID_EXPLORATION_MUJOCO, entry_point="sim:make_exploration_mujoco_time_limited", **CHECKER)

# Joint exploration and landmark localization (docs/EXPLORATION.md), limited at its horizon too.
ENV_ID_EXPLORATION = "JointExploration2D-v0"
if ENV_ID_EXPLORATION not in gym.registry:
    gym.register(id=ENV_ID_EXPLORATION, entry_point="sim.exploration_env:make_time_limited", **CHECKER)

__all__ = [
    "ENV_ID_2D",
    "ENV_ID_EXPLORATION",
    "ENV_ID_EXPLORATION_MUJOCO",
    "ENV_ID_MUJOCO",
    "PRESETS",
    "SensorConfig",
    "TaskConfig",
]
