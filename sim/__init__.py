"""Information-theoretic active landmark localization: the task, its math and its environments.

Importing ``sim`` registers ``LandmarkLocalization2D-v0`` (and, when MuJoCo is
available, ``LandmarkLocalizationMuJoCo-v0``) with gymnasium.
"""

from __future__ import annotations

import importlib.util

import gymnasium as gym

from sim.config import PRESETS, SensorConfig, TaskConfig

ENV_ID_2D = "LandmarkLocalization2D-v0"
ENV_ID_MUJOCO = "LandmarkLocalizationMuJoCo-v0"

MAX_EPISODE_STEPS = 200
"""TimeLimit of the registered environments: a safety net above every preset horizon.

Episodes end by termination at the task's own ``horizon`` (a finite-horizon task,
so PPO must not bootstrap past it); the TimeLimit only guards custom horizons.
"""

if ENV_ID_2D not in gym.registry:
    gym.register(
        id=ENV_ID_2D,
        entry_point="sim.landmark_env:LandmarkLocalization2DEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )

# Guarded and lazy: registering must not import mujoco, whose OpenGL backend is chosen by
# sim.mujoco before the first import.
if importlib.util.find_spec("mujoco") is not None and ENV_ID_MUJOCO not in gym.registry:
    gym.register(
        id=ENV_ID_MUJOCO,
        entry_point="sim.mujoco.env:LandmarkLocalizationMuJoCoEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )

# Joint exploration and landmark localization (docs/EXPLORATION.md).
ENV_ID_EXPLORATION = "JointExploration2D-v0"
if ENV_ID_EXPLORATION not in gym.registry:
    gym.register(
        id=ENV_ID_EXPLORATION,
        entry_point="sim.exploration_env:JointExploration2DEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )

__all__ = ["ENV_ID_2D", "ENV_ID_MUJOCO", "MAX_EPISODE_STEPS", "PRESETS", "SensorConfig", "TaskConfig"]
