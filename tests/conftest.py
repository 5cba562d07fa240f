import ast
import functools
import json
import os
import signal
import threading
from pathlib import Path

import pytest

# Headless rendering everywhere in the tests; users may override.
os.environ.setdefault("MUJOCO_GL", "egl")

TIME_LIMIT_S = {"fast": 300.0, "slow": 1800.0}
"""Wall seconds a test's setup and its call may each take, by tier (``@pytest.mark.time_limit(s)`` overrides)."""

TRAINING_CALLS = frozenset({"train"})
"""Names whose use in a test body means it trains PPO (the loop's ``train``); tests that train through a
command instead carry ``@pytest.mark.training`` themselves."""


@functools.cache
def _imports_mujoco(path: Path) -> bool:
    """Whether the test module imports MuJoCo or the MuJoCo side of ``sim`` anywhere."""
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        if any(n == "mujoco" or n.startswith(("mujoco.", "sim.mujoco")) for n in names):
            return True
    return False


def _trains(item: pytest.Item) -> bool:
    """Whether the test is marked ``training`` or calls the training loop itself."""
    code = getattr(getattr(item, "function", None), "__code__", None)
    return item.get_closest_marker("training") is not None or bool(code and TRAINING_CALLS & set(code.co_names))


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Mark each test by what it needs: ``mujoco``, ``training`` and ``packaging``; training and wheels are slow."""
    for item in items:
        path = Path(item.fspath)
        if _imports_mujoco(path):
            item.add_marker(pytest.mark.mujoco)
        if _trains(item):
            item.add_marker(pytest.mark.training)
            item.add_marker(pytest.mark.slow)
        if path.name == "test_packaging.py":
            item.add_marker(pytest.mark.packaging)
            if "installed" in getattr(item, "fixturenames", ()):
                item.add_marker(pytest.mark.slow)  # builds a wheel


def _time_limit(item: pytest.Item) -> float:
    marker = item.get_closest_marker("time_limit")
    if marker is not None:
        return float(marker.args[0])
    return TIME_LIMIT_S["slow" if item.get_closest_marker("slow") else "fast"]


class TimeLimitExceeded(Exception):
    """A test's setup or call ran past its time limit."""


def _limited(item: pytest.Item, phase: str):
    """Run a test phase under its time limit (SIGALRM; where there is none, unlimited)."""
    if not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        yield
        return
    limit = _time_limit(item)

    def expired(signum, frame):
        raise TimeLimitExceeded(f"{item.nodeid}: {phase} ran past its time limit of {limit:.0f} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    yield from _limited(item, "setup")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    yield from _limited(item, "the test")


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
