import json
import os

import pytest

# Headless rendering everywhere in the tests; users may override.
os.environ.setdefault("MUJOCO_GL", "egl")


def write_manifest(checkpoint, model, task=None):
    """Write the ``manifest.json`` training would write beside ``checkpoint`` (its model and task)."""
    manifest = {"model": model, "task": task or {}}
    checkpoint.with_name("manifest.json").write_text(json.dumps(manifest))


def save_untrained_checkpoints(root, folders, n_landmarks=3, fov_shape="disc"):
    """Save one untrained model per folder as ``root/<folder>/n<N>/seed<S>/model.zip`` for every seed.

    Args:
        root: Checkpoint root (a ``pathlib.Path``).
        folders: ``{folder: "ppo-att" | "ppo-mlp"}``.
        n_landmarks: Landmark count of the models.
        fov_shape: FoV of the environment the models are built on.
    """
    from stable_baselines3 import PPO

    from policies.checkpoints import SEEDS, checkpoint_path
    from policies.networks import policy_class, policy_kwargs
    from sim.vec_env import LandmarkVecEnv

    env = LandmarkVecEnv(2, n_landmarks=n_landmarks, fov_shape=fov_shape)
    for model in sorted(set(folders.values())):
        ppo = PPO(policy_class(model), env, device="cpu", policy_kwargs=policy_kwargs(model), n_steps=16, batch_size=32)
        for folder in (f for f, m in folders.items() if m == model):
            for seed in SEEDS:
                path = checkpoint_path(folder, n_landmarks, seed, root)
                path.parent.mkdir(parents=True)
                ppo.save(path)
                task = {"n_landmarks": n_landmarks, "sensor": {"fov_shape": fov_shape}}
                write_manifest(path, model, task)
    return root


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Tiny (untrained) PPO-att and PPO-mlp checkpoints for 3 landmarks, three seeds each."""
    return save_untrained_checkpoints(tmp_path_factory.mktemp("ckpt"), {"ppo-att": "ppo-att", "ppo-mlp": "ppo-mlp"})


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    """An episode file of 6 episodes each for 3 and 5 landmarks (seed 1)."""
    from policies.episodes import episode_document, generate_episode_sets

    path = tmp_path_factory.mktemp("ep") / "episodes.json"
    path.write_text(json.dumps(episode_document(generate_episode_sets([3, 5], 6, seed=1))))
    return path
