"""Training: improvement over random, settings and their flags, resume, checkpoints, reruns, export."""

import io
import json
import os
import signal
import subprocess
import sys
import time
import typing
import zipfile
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import torch

import sim.io
from policies.checkpoints import load_policy
from policies.experiments import train as train_cli
from policies.experiments import train_pretrained as pretrained_cli
from policies.rollouts import model_actor, run_batch
from policies.run import RunMismatch, TrainRun
from policies.run_folder import read_checkpoint_state, saved_steps
from policies.settings import CHECKS, PPOSettings, field_docs
from policies.tasks.landmark import LandmarkOptions, validation_set
from policies.training import train
from sim.config import TaskConfig

ROOT = Path(__file__).resolve().parent.parent
SMALL = PPOSettings(
    n_envs=16,
    n_steps=32,
    batch_size=256,
    n_epochs=10,
    eval_every=4096,
    eval_episodes=32,
    checkpoint_every=4096,
    torch_threads=1,
)
TINY_FLAGS = [
    "--landmarks",
    "3",
    "--n-envs",
    "4",
    "--n-steps",
    "32",
    "--batch-size",
    "64",
    "--n-epochs",
    "1",
    "--eval-every",
    "256",
    "--eval-episodes",
    "4",
    "--checkpoint-every",
    "128",
    "--torch-threads",
    "1",
    "--no-progress",
]
RUN_FILES = {"checkpoint.zip", "model.zip", "manifest.json", "tb"}


def call(module, *argv):
    """``module.main(argv)`` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    threads = torch.get_num_threads()
    try:
        with redirect_stdout(out), redirect_stderr(err):
            code = module.main([str(a) for a in argv])
    finally:
        torch.set_num_threads(threads)
    return code, out.getvalue(), err.getvalue()


def assert_only_run_files(folder):
    """Every entry of ``folder`` is a run file: no temporary of any name is left."""
    names = {p.name for p in Path(folder).iterdir()}
    assert names <= RUN_FILES, names - RUN_FILES


def snapshot(folder):
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in Path(folder).rglob("*")}


def random_actor(seed):
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1, 1, (len(obs), 2))


def test_short_training_beats_random(tmp_path):
    task = TaskConfig.preset(3)
    run = TrainRun(tmp_path / "run", LandmarkOptions("ppo-att", task), seed=0, total_steps=24_576, settings=SMALL)
    manifest = train(run, resume=False, progress_bar=False, log_tensorboard=False)
    episodes = validation_set(task, 64).episodes
    seeds = list(range(64))
    trained = np.mean([r.reward for r in run_batch(model_actor(load_policy(run.best_model)), task, episodes, seeds)])
    rand = np.mean([r.reward for r in run_batch(random_actor(0), task, episodes, seeds)])
    assert trained > rand + 1.0, (trained, rand)
    assert manifest["steps"] == 24_576 and manifest["seed"] == 0 and manifest["command"] == ""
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
        ("vf_coef", 0.0, "vf_coef must be a finite number > 0"),
        ("eval_episodes", 0, "eval_episodes must be a positive integer"),
    ],
)
def test_settings_reject_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        PPOSettings(**{field: value})


def test_every_setting_is_documented_checked_and_a_flag():
    names = [f.name for f in fields(PPOSettings)]
    docs = field_docs(PPOSettings)
    assert sorted(docs) == sorted(names) and all(len(docs[n]) > 10 for n in names)
    assert sorted(CHECKS) == sorted(names)
    train_script = train_cli
    hints = typing.get_type_hints(PPOSettings)
    help_text = " ".join(
        subprocess.run(
            [sys.executable, str(ROOT / "scripts" / "train.py"), "--help"], capture_output=True, text=True, check=True
        ).stdout.split()
    )
    for f in fields(PPOSettings):
        flag = "--" + f.name.replace("_", "-")
        assert f"{flag} {hints[f.name].__name__.upper()} {docs[f.name]} (default {f.default})" in help_text
        value = hints[f.name]("3")
        assert getattr(train_script.parse_args([flag, "3"]), f.name) == value, flag
        assert getattr(train_script.parse_args([]), f.name) is None  # unset: the dataclass's default applies
    # The flags the README uses.
    args = train_script.parse_args(
        "--lr-final-fraction 0 --clip-range 0.1 --log-std-init -0.5 --steps 10 --landmarks 3 5 --model ppo-mlp "
        "--seed 4 --fresh".split()
    )
    assert (args.lr_final_fraction, args.clip_range, args.log_std_init, args.steps) == (0.0, 0.1, -0.5, 10)
    assert (args.landmarks, args.model, args.seed, args.fresh) == ([3, 5], "ppo-mlp", 4, True)


def test_settings_reach_the_model(tmp_path):
    settings = replace(SMALL, log_std_init=-0.5, lr_final_fraction=0.0)
    run = TrainRun(
        tmp_path / "run", LandmarkOptions("ppo-att", TaskConfig.preset(3)), seed=0, total_steps=512, settings=settings
    )
    train(run, resume=False, progress_bar=False, log_tensorboard=False)
    model = load_policy(run.checkpoint)
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), -0.5, atol=0.05)
    assert model.lr_schedule(0.0) == 0.0 and model.lr_schedule(1.0) == SMALL.learning_rate


def test_resume_carries_the_step_count_on_and_leaves_no_temporaries(tmp_path):
    task = TaskConfig.preset(3)
    out = tmp_path / "run"
    out.mkdir()
    # What killed writes leave behind, of this version and of older ones.
    for name in (".tmp-checkpoint.zip.1a2b3c4d.zip", ".train_state.json.k2j3h4", ".checkpoint.tmp.zip"):
        (out / name).write_bytes(b"partial")
    first = TrainRun(out, LandmarkOptions("ppo-mlp", task), seed=1, total_steps=4096, settings=SMALL)
    train(first, resume=True, progress_bar=False, log_tensorboard=False)
    assert read_checkpoint_state(first.checkpoint)["steps"] == 4096
    assert_only_run_files(out)
    second = TrainRun(out, LandmarkOptions("ppo-mlp", task), seed=1, total_steps=8192, settings=SMALL)
    manifest = train(second, resume=True, progress_bar=False, log_tensorboard=False)
    assert manifest["steps"] == 8192
    evals = read_checkpoint_state(second.checkpoint)["evaluations"]
    assert [e["steps"] for e in evals] == [4096, 8192]
    assert_only_run_files(out)


def test_checkpoint_holds_its_training_state(tmp_path):
    run = TrainRun(
        tmp_path / "run", LandmarkOptions("ppo-att", TaskConfig.preset(3)), seed=0, total_steps=1024, settings=SMALL
    )
    manifest = train(run, resume=False, progress_bar=False, log_tensorboard=False)
    state = read_checkpoint_state(run.checkpoint)
    assert state["steps"] == saved_steps(run.checkpoint) == manifest["steps"] == 1024
    assert state["run"]["settings"] == manifest["settings"] and state["run"]["model"] == "ppo-att"
    assert saved_steps(run.best_model) == state["best_steps"] == manifest["best_validation"]["steps"]
    assert not (run.out / "train_state.json").exists()  # no second file to fall behind


@pytest.mark.training
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_checkpoints_and_rerun_resumes(tmp_path, sig):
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
        "100000",
        "--eval-every",
        "100000",
        "--torch-threads",
        "1",
        "--no-progress",
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "tb").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(1.5)  # training; no checkpoint is due before step 100000
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert "resume" in err
    steps = read_checkpoint_state(out / "checkpoint.zip")["steps"]
    assert steps >= 512 and steps % 512 == 0 and saved_steps(out / "checkpoint.zip") == steps
    cmd[cmd.index("2000000")] = str(steps + 1024)
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"resuming {out} from step {steps}" in done.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["steps"] == steps + 1024
    assert "scripts/train.py" in manifest["command"]
    assert_only_run_files(out)


@pytest.mark.training
def test_rerun_of_a_finished_run_completes_what_a_kill_left(tmp_path):
    train_script = train_cli
    out = tmp_path / "run"
    argv = [*TINY_FLAGS, "--steps", "512", "--out", out]
    code, stdout, err = call(train_script, *argv)
    assert code == 0, err
    manifest = json.loads((out / "manifest.json").read_text())
    # Killed before the manifest: the rerun writes it.
    (out / "manifest.json").unlink()
    code, stdout, err = call(train_script, *argv)
    assert code == 0, err
    assert "complete" in stdout and "completing" in err
    again = json.loads((out / "manifest.json").read_text())
    assert {k: v for k, v in again.items() if k != "wall_time_s"} == {
        k: v for k, v in manifest.items() if k != "wall_time_s"
    }
    # Killed between the final checkpoint and its best model: the rerun restores the best model.
    state = read_checkpoint_state(out / "checkpoint.zip")
    assert state["best_steps"] is not None
    if state["best_steps"] == state["steps"]:
        (out / "model.zip").unlink()
        code, stdout, err = call(train_script, *argv)
        assert code == 0, err
        assert saved_steps(out / "model.zip") == state["best_steps"]
    # A complete run's rerun changes nothing but the manifest, and exits 0.
    code, stdout, err = call(train_script, *argv)
    assert code == 0 and "complete" in stdout, err
    assert_only_run_files(out)


@pytest.mark.training
def test_resume_with_other_settings_is_refused_and_changes_nothing(tmp_path):
    train_script = train_cli
    out = tmp_path / "run"
    argv = [*TINY_FLAGS, "--steps", "256", "--out", out]
    assert call(train_script, *argv)[0] == 0
    before = snapshot(out)
    code, _, err = call(train_script, *argv, "--steps", "512", "--n-epochs", "2", "--model", "ppo-mlp")
    assert code == 2, err
    line = err.strip()
    assert "\n" not in line and "--n-epochs" in line and "--model" in line and "--fresh" in line, err
    assert "--steps" not in line.split("settings:")[1]  # the budget may change
    assert snapshot(out) == before
    code, _, err = call(train_script, *argv, "--motion-noise", "0.1")
    assert code == 2 and "--motion-noise" in err
    assert snapshot(out) == before
    # Same settings, a larger budget: resumes; --fresh: starts over with the new settings.
    code, _, err = call(train_script, *argv, "--steps", "512")
    assert code == 0 and "resuming" in err, err
    code, _, err = call(train_script, *argv, "--n-epochs", "2", "--fresh")
    assert code == 0, err
    assert json.loads((out / "manifest.json").read_text())["settings"]["n_epochs"] == 2


def test_library_raises_a_mismatch_naming_the_settings(tmp_path):
    run = TrainRun(
        tmp_path / "run", LandmarkOptions("ppo-att", TaskConfig.preset(3)), seed=0, total_steps=512, settings=SMALL
    )
    train(run, resume=False, progress_bar=False, log_tensorboard=False)
    other = replace(run, settings=replace(SMALL, learning_rate=1e-3), seed=3)
    with pytest.raises(RunMismatch) as info:
        train(other, progress_bar=False, log_tensorboard=False)
    assert {k for k, _, _ in info.value.differences} == {"settings.learning_rate", "seed"}


def test_fresh_run_killed_before_its_first_evaluation_keeps_no_old_run_files(tmp_path, monkeypatch):
    out = tmp_path / "run"
    old = TrainRun(out, LandmarkOptions("ppo-att", TaskConfig.preset(3)), seed=0, total_steps=512, settings=SMALL)
    train(old, resume=False, progress_bar=False, log_tensorboard=False)
    assert (out / "manifest.json").is_file() and (out / "model.zip").is_file()

    class Killed(BaseException):
        pass

    real_replace = os.replace

    def replace_then_die(src, dst):
        real_replace(src, dst)
        if Path(dst).name == "checkpoint.zip":
            raise Killed

    monkeypatch.setattr(sim.io.os, "replace", replace_then_die)
    settings = replace(SMALL, eval_every=100_000, checkpoint_every=512)
    new = TrainRun(
        out, LandmarkOptions("ppo-mlp", TaskConfig.preset(3)), seed=5, total_steps=100_000, settings=settings
    )
    with pytest.raises(Killed):
        train(new, resume=False, progress_bar=False, log_tensorboard=False)
    assert not (out / "manifest.json").exists() and not (out / "model.zip").exists()
    assert read_checkpoint_state(out / "checkpoint.zip")["run"]["model"] == "ppo-mlp"


@pytest.mark.training
def test_corrupt_checkpoint_is_named_in_one_line(tmp_path):
    train_script = train_cli
    out = tmp_path / "run"
    argv = [*TINY_FLAGS, "--steps", "256", "--out", out]
    assert call(train_script, *argv)[0] == 0
    ckpt = out / "checkpoint.zip"
    good = ckpt.read_bytes()
    # A state member that is not JSON.
    with zipfile.ZipFile(ckpt) as src, zipfile.ZipFile(tmp_path / "bad.zip", "w") as dst:
        for item in src.namelist():
            dst.writestr(item, b"{not json" if item == "train_state.json" else src.read(item))
    for damaged in ((tmp_path / "bad.zip").read_bytes(), good[: len(good) // 2], b"garbage"):
        ckpt.write_bytes(damaged)
        code, _, err = call(train_script, *argv, "--steps", "512")
        assert code == 2, err
        assert err.count("\n") == 1 and str(ckpt) in err and "--fresh" in err, err


def test_fresh_process_loads_and_gives_same_actions(tmp_path):
    task = TaskConfig.preset(5)
    run = TrainRun(tmp_path / "run", LandmarkOptions("ppo-att", task), seed=0, total_steps=2048, settings=SMALL)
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
    run = TrainRun(tmp_path / "run", LandmarkOptions("ppo-att", task), seed=0, total_steps=2048, settings=SMALL)
    first = train(run, resume=False, progress_bar=False, log_tensorboard=False)["wall_time_s"]
    assert first > 0
    more = TrainRun(tmp_path / "run", LandmarkOptions("ppo-att", task), seed=0, total_steps=4096, settings=SMALL)
    assert train(more, resume=True, progress_bar=False, log_tensorboard=False)["wall_time_s"] > first


@pytest.mark.training
def test_train_pretrained_trains_with_its_torch_threads_and_exports(tmp_path):
    pretrained = pretrained_cli
    runs, dest = tmp_path / "runs", tmp_path / "pretrained"
    argv = ["--groups", "ppo-mlp", "--landmarks", "3", "--seeds", "0", "--runs", runs, "--dest", dest]
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(3)
        code = pretrained.main([str(a) for a in [*argv, "--steps", "2048", "--torch-threads", "1"]])
        assert torch.get_num_threads() == 1  # the training ran with the flag's threads
    finally:
        torch.set_num_threads(threads)
    assert code == 0
    exported = dest / "ppo-mlp" / "n3" / "seed0"
    manifest = json.loads((exported / "manifest.json").read_text())
    assert manifest["settings"]["torch_threads"] == 1 and manifest["steps"] == 2048
    assert "--torch-threads 1" in manifest["command"] and manifest["exported_from"].endswith("model.zip")
    assert json.loads((exported / "train_state.json").read_text())["steps"] == 2048
    assert load_policy(exported / "model.zip").num_timesteps == manifest["best_validation"]["steps"]
    # A run killed before its export is exported by the rerun; an exported one is skipped.
    (exported / "manifest.json").unlink()
    code, stdout, err = call(pretrained, *argv, "--steps", "2048", "--torch-threads", "1")
    assert code == 0 and "exported" in stdout, err
    code, stdout, err = call(pretrained, *argv, "--steps", "2048", "--torch-threads", "1")
    assert code == 0 and "skipping" in stdout, err


def test_init_from_starts_with_the_models_weights_and_the_manifest_names_it(tmp_path):
    source = tmp_path / "source"
    assert call(train_cli, *TINY_FLAGS, "--steps", "256", "--out", source)[0] == 0
    out = tmp_path / "tuned"
    argv = [*TINY_FLAGS, "--steps", "128", "--eval-every", "128", "--learning-rate", "1e-12", "--out", out]
    code, _, err = call(train_cli, *argv, "--init-from", source / "model.zip")
    assert code == 0, err
    # A learning rate of ~0: the fine-tuned weights are the source's, not a fresh initialization.
    tuned, start = load_policy(out / "model.zip").policy, load_policy(source / "model.zip").policy
    for (name, a), b in zip(tuned.state_dict().items(), start.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6, msg=name)
    fresh = tmp_path / "fresh"
    assert call(train_cli, *argv[:-1], fresh)[0] == 0
    drift = max(
        float((a - b).abs().max())
        for a, b in zip(
            load_policy(fresh / "model.zip").policy.state_dict().values(), start.state_dict().values(), strict=True
        )
    )
    assert drift > 1e-3  # a fresh run does not start where the source ended
    record = json.loads((out / "manifest.json").read_text())["init_from"]
    source_manifest = json.loads((source / "manifest.json").read_text())
    assert record["path"] == str(source / "model.zip") and len(record["sha256"]) == 64
    assert record["manifest"] == {k: source_manifest[k] for k in ("command", "seed", "commit")}
    # The identity holds the source's content: a resume from another model is refused and changes nothing.
    before = snapshot(out)
    code, _, err = call(train_cli, *argv, "--steps", "256", "--init-from", fresh / "model.zip")
    assert code == 2 and "--init-from" in err, err
    assert snapshot(out) == before


def test_init_from_a_file_that_is_no_model_of_the_network_is_refused_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    code, _, err = call(train_cli, *TINY_FLAGS, "--steps", "128", "--out", out, "--init-from", tmp_path / "none.zip")
    assert code == 2 and "no such model file" in err, err
    mlp = tmp_path / "mlp"
    assert call(train_cli, *TINY_FLAGS, "--steps", "128", "--model", "ppo-mlp", "--out", mlp)[0] == 0
    (out / "keep.txt").parent.mkdir()
    (out / "keep.txt").write_text("user data")
    code, _, err = call(train_cli, *TINY_FLAGS, "--steps", "128", "--out", out, "--init-from", mlp / "model.zip")
    assert code == 2 and "is not a model of this network" in err, err
    assert {p.name for p in out.iterdir()} == {"keep.txt"}
