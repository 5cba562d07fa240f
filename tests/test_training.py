"""Training: improvement over random, resume, atomic checkpoints, fresh-process loading."""

import json
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from policies.evaluation import load_policy, model_actor, run_batch
from policies.training import PPOSettings, TrainRun, train, validation_set
from sim.config import TaskConfig

ROOT = Path(__file__).resolve().parent.parent
SMALL = PPOSettings(
    n_envs=16, n_steps=32, batch_size=256, n_epochs=10, eval_every=4096, eval_episodes=32, checkpoint_every=4096
)


def random_actor(seed):
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1, 1, (len(obs), 2))


def test_short_training_beats_random(tmp_path):
    task = TaskConfig.preset(3)
    run = TrainRun(tmp_path / "run", "ppo-att", task, seed=0, total_steps=24_576, settings=SMALL)
    manifest = train(run, resume=False, progress_bar=False, log_tensorboard=False)
    episodes = validation_set(task, 64).episodes
    seeds = list(range(64))
    trained = np.mean([r.reward for r in run_batch(model_actor(load_policy(run.best_model)), task, episodes, seeds)])
    rand = np.mean([r.reward for r in run_batch(random_actor(0), task, episodes, seeds)])
    assert trained > rand + 1.0, (trained, rand)
    assert manifest["steps"] >= 24_576 and manifest["seed"] == 0 and manifest["command"] == ""
    assert {"commit", "wall_time_s", "final_validation", "task", "settings"} <= manifest.keys()


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("n_envs", 0, "n_envs must be a positive integer"),
        ("batch_size", 1.5, "batch_size must be a positive integer"),
        ("learning_rate", -1e-3, "learning_rate must be a finite number > 0"),
        ("lr_final_fraction", 1.5, r"lr_final_fraction must be a number in \[0, 1\]"),
        ("gamma", -0.1, r"gamma must be a number in \[0, 1\]"),
        ("ent_coef", float("inf"), "ent_coef must be a finite number >= 0"),
        ("log_std_init", float("nan"), "log_std_init must be a finite number"),
        ("torch_threads", -2, r"torch_threads \(0: torch.s default\) must be an integer >= 0"),
    ],
)
def test_settings_reject_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        PPOSettings(**{field: value})


def test_settings_reach_the_model(tmp_path):
    settings = replace(SMALL, log_std_init=-0.5, lr_final_fraction=0.0)
    run = TrainRun(tmp_path / "run", "ppo-att", TaskConfig.preset(3), seed=0, total_steps=512, settings=settings)
    train(run, resume=False, progress_bar=False, log_tensorboard=False)
    model = load_policy(run.checkpoint)
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), -0.5, atol=0.05)
    assert model.lr_schedule(0.0) == 0.0 and model.lr_schedule(1.0) == SMALL.learning_rate


def test_resume_carries_the_step_count_on(tmp_path):
    task = TaskConfig.preset(3)
    first = TrainRun(tmp_path / "run", "ppo-mlp", task, seed=1, total_steps=4096, settings=SMALL)
    train(first, resume=False, progress_bar=False, log_tensorboard=False)
    state = json.loads(first.state_file.read_text())
    assert state["steps"] == 4096
    second = TrainRun(tmp_path / "run", "ppo-mlp", task, seed=1, total_steps=8192, settings=SMALL)
    manifest = train(second, resume=True, progress_bar=False, log_tensorboard=False)
    assert manifest["steps"] == 8192
    evals = json.loads(second.state_file.read_text())["evaluations"]
    assert [e["steps"] for e in evals] == [4096, 8192]
    assert not list((tmp_path / "run").glob(".*tmp*"))  # no temporary files left behind


def test_ctrl_c_checkpoints_and_rerun_resumes(tmp_path):
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        str(ROOT / "scripts" / "train.py"),
        "--landmarks",
        "3",
        "--steps",
        "2000000",
        "--out",
        str(out),
        "--n-envs",
        "16",
        "--n-steps",
        "32",
        "--batch-size",
        "512",
        "--n-epochs",
        "1",
        "--checkpoint-every",
        "2048",
        "--eval-every",
        "100000",
        "--no-progress",
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "checkpoint.zip").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "resume" in err
    steps = json.loads((out / "train_state.json").read_text())["steps"]
    assert steps >= 2048
    cmd[cmd.index("2000000")] = str(steps + 1024)
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"resuming {out} from step {steps}" in done.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["steps"] >= steps + 1024
    assert "scripts/train.py" in manifest["command"]


def test_fresh_process_loads_and_gives_same_actions(tmp_path):
    task = TaskConfig.preset(5)
    run = TrainRun(tmp_path / "run", "ppo-att", task, seed=0, total_steps=2048, settings=SMALL)
    train(run, resume=False, progress_bar=False, log_tensorboard=False)
    obs = np.random.default_rng(0).uniform(0.5, 5, (4, 22)).astype(np.float32)
    here = load_policy(run.best_model).predict(obs, deterministic=True)[0]
    np.save(tmp_path / "obs.npy", obs)
    code = (
        "import sys, numpy as np; from stable_baselines3 import PPO; "
        f"m = PPO.load({str(run.best_model)!r}, device='cpu'); "
        f"a = m.predict(np.load({str(tmp_path / 'obs.npy')!r}), deterministic=True)[0]; "
        f"np.save({str(tmp_path / 'act.npy')!r}, a)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path, timeout=120)
    np.testing.assert_array_equal(np.load(tmp_path / "act.npy"), here)


def test_wall_time_is_recorded_and_carried_over_resumes(tmp_path):
    task = TaskConfig.preset(3)
    run = TrainRun(tmp_path / "run", "ppo-att", task, seed=0, total_steps=2048, settings=SMALL)
    first = train(run, resume=False, progress_bar=False, log_tensorboard=False)["wall_time_s"]
    assert first > 0
    more = TrainRun(tmp_path / "run", "ppo-att", task, seed=0, total_steps=4096, settings=SMALL)
    assert train(more, resume=True, progress_bar=False, log_tensorboard=False)["wall_time_s"] > first
