"""Throughput figures, each measured against its baseline in the same run.

1. Environment only: the batched ``LandmarkVecEnv`` vs the per-step gymnasium
   environment (8 landmarks, random actions), in env-steps/s.
2. Training: the project's default PPO-att training vs the paper's setup (SB3
   defaults: n_steps 2048, batch 64, 10 epochs, one gymnasium environment in a
   ``DummyVecEnv``), in env-steps/s, and their ratio.
3. The MuJoCo environment with depth and segmentation (when it is available): steps/s
   per fidelity preset, the bare render loop of the same scene (``mjr_render`` +
   ``mjr_readPixels``, the limit) in frames/s, and the share of a step outside it
   (:mod:`sim.mujoco.benchmark`); and the rendered-dataset export's frames/s at
   100 × 100 and 640 × 480 (``dataset_frames_per_s``,
   :func:`policies.experiments.render_dataset.bench`).
4. Joint exploration training (docs/EXPLORATION.md, docs/METHOD.md §8): the joint
   network with its settings vs PPO-att training of the landmark task with the same
   PPO settings, alternated in this run with the same torch threads, in env-steps/s
   (wall and per CPU-second) and their ratio, with the load average.
5. Time to quality (:mod:`policies.experiments.time_to_quality`): training wall time
   of PPO-att with the default settings until its validation reward first reaches
   the paper's (30.27 at 5 landmarks), validations excluded
   (``time_to_paper_reward_s``; with its steps, CPU seconds, settings and curve; null
   if it is not reached within ``--ttq-max-steps``). ``--ttq-baseline`` measures the
   committed models' settings (``scripts/sweeps/pretrained.toml``, with the same torch
   threads) right after, in the same run.

Usage:
    python scripts/benchmark.py [--json PATH] [--train-steps N] [--paper-steps N] [--exploration-steps N]
    python scripts/benchmark.py --skip-time-to-quality
    python scripts/benchmark.py --only-time-to-quality --ttq-baseline
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from policies.experiments.time_to_quality import PAPER_REWARD, QualityTarget, measure, summary
from policies.settings import PAPER_SETTINGS, PPOSettings
from policies.tasks.landmark import make_env, new_model
from sim.config import TaskConfig
from sim.io import atomic_write_json, ensure_writable_dir
from sim.landmark_env import LandmarkLocalization2DEnv
from sim.vec_env import LandmarkVecEnv


def env_throughput(n_landmarks: int, steps: int, n_envs: int) -> tuple[float, float]:
    """Env-steps/s of the batched env (``n_envs``) and of the single gymnasium env."""
    rng = np.random.default_rng(0)
    venv = LandmarkVecEnv(n_envs, n_landmarks=n_landmarks)
    venv.seed(0)
    venv.reset()
    actions = rng.uniform(-1, 1, (steps // n_envs, n_envs, 2))
    start = time.perf_counter()
    for a in actions:
        venv.step(a)
    batched = len(actions) * n_envs / (time.perf_counter() - start)

    env = LandmarkLocalization2DEnv(n_landmarks=n_landmarks)
    env.reset(seed=0)
    single_actions = rng.uniform(-1, 1, (steps // 4, 2))
    start = time.perf_counter()
    for a in single_actions:
        if env.step(a)[2]:
            env.reset()
    single = len(single_actions) / (time.perf_counter() - start)
    return batched, single


TWIN_REPEATS = 3
"""Interleaved repeats of the twin and paper batched envs (the median of each is reported)."""


def batched_throughput(n_landmarks: int, steps: int, n_envs: int, sensor_model: str | None, **task: Any) -> float:
    """Env-steps/s of the batched env with a sensor model (None: the paper's sensor)."""
    venv = LandmarkVecEnv(n_envs, n_landmarks=n_landmarks, sensor_model=sensor_model, **task)
    venv.seed(0)
    venv.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (max(1, steps // n_envs), n_envs, 2))
    start = time.perf_counter()
    for a in actions:
        venv.step(a)
    return len(actions) * n_envs / (time.perf_counter() - start)


def twin_figures(steps: int, n_envs: int = 64, n_landmarks: int = 5) -> dict[str, Any]:
    """Batched env-steps/s of each twin against the paper's batched env, interleaved in the same run."""
    square = {"fov_shape": "square", "fov_size": 2.0}
    runs: dict[str, list[float]] = {"paper": [], "realistic": [], "harsh": []}
    for _ in range(TWIN_REPEATS):
        for name in runs:
            model = None if name == "paper" else name
            runs[name].append(batched_throughput(n_landmarks, steps, n_envs, model, **square))
    median = {k: float(np.median(v)) for k, v in runs.items()}
    return {
        "twin_vec_env_steps_per_s": {k: round(v) for k, v in median.items()},
        "twin_vs_paper_vec_env": {k: round(median[k] / median["paper"], 3) for k in ("realistic", "harsh")},
    }


def train_throughput(settings: PPOSettings, steps: int, paper_env: bool, n_landmarks: int = 5) -> float:
    """Env-steps/s of PPO-att training with ``settings`` (model construction excluded)."""
    task = TaskConfig.preset(n_landmarks)
    if paper_env:
        env = DummyVecEnv([lambda: Monitor(LandmarkLocalization2DEnv(task=task))])
        env.seed(0)
    else:
        env = make_env(task, settings, seed=0)
    torch.set_num_threads(settings.torch_threads if settings.torch_threads > 0 else torch.get_num_threads())
    model = new_model("ppo-att", env, settings, seed=0)
    start = time.perf_counter()
    model.learn(steps)
    return model.num_timesteps / (time.perf_counter() - start)


def landmark_figures(batched: float, single: float, default: float, paper: float) -> dict[str, Any]:
    """The JSON figures of the landmark task from the measured rates (env-steps/s), ratios included.

    Args:
        batched: The batched environment's rate.
        single: The gymnasium environment's rate (the baseline of ``batched``).
        default: Training with the default settings.
        paper: Training with the paper's setup (the baseline of ``default``).

    """
    return {
        "env_batched_steps_per_s": batched,
        "env_single_steps_per_s": single,
        "env_ratio": batched / single,
        "train_steps_per_s": default,
        "paper_setup_steps_per_s": paper,
        "ratio": default / paper,
        "default_settings": asdict(PPOSettings()),
    }


def _timed_learn(model, steps: int) -> tuple[float, float]:
    """Wall and process CPU seconds of ``model.learn(steps)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(steps)
    return time.perf_counter() - wall, time.process_time() - cpu


def exploration_train_figures(steps: int, threads: int, repeats: int = 2) -> dict[str, float | str]:
    """Joint exploration training vs landmark training, alternated in this process (docs/EXPLORATION.md).

    Both use the same PPO settings, the joint task's
    (:data:`policies.tasks.exploration.EXPLORATION_SETTINGS`, default joint network), with
    ``threads`` torch threads, validation and checkpoints left out, so the ratio compares the
    tasks' environments and networks. They alternate
    ``repeats`` times so that a change of the machine's load hits both alike; the
    figures are total steps over total time.
    """
    from policies.tasks.exploration import EXPLORATION_SETTINGS, EXPLORATION_TASK, ExplorationOptions
    from sim.exploration_env import ExplorationConfig

    torch.set_num_threads(threads)
    land_settings = replace(EXPLORATION_SETTINGS, torch_threads=threads)
    joint_settings = replace(EXPLORATION_SETTINGS, torch_threads=threads)
    joint_options = ExplorationOptions(ExplorationConfig(rho=0.2))
    times = {"landmark": [0.0, 0.0], "exploration": [0.0, 0.0]}
    load_before = os.getloadavg()
    for _ in range(repeats):
        land = new_model("ppo-att", make_env(TaskConfig.preset(5), land_settings, seed=0), land_settings, seed=0)
        joint_env = EXPLORATION_TASK.make_env(joint_options, joint_settings, 0)
        joint = EXPLORATION_TASK.new_model(joint_options, joint_env, joint_settings, 0, None)
        for name, model in (("landmark", land), ("exploration", joint)):
            wall, cpu = _timed_learn(model, steps)
            times[name][0] += wall
            times[name][1] += cpu
    total = steps * repeats
    land_wall, land_cpu = (total / t for t in times["landmark"])
    joint_wall, joint_cpu = (total / t for t in times["exploration"])
    try:
        uptime = subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        uptime = ""
    return {
        "exploration_train_steps_per_s": joint_wall,
        "landmark_train_steps_per_s_same_run": land_wall,
        "exploration_train_ratio": land_wall / joint_wall,
        "exploration_train_steps_per_cpu_s": joint_cpu,
        "landmark_train_steps_per_cpu_s_same_run": land_cpu,
        "exploration_train_ratio_cpu": land_cpu / joint_cpu,
        "exploration_train_threads": threads,
        "exploration_1e6_steps_min": 1e6 / joint_wall / 60,
        "landmark_1e6_steps_min_same_run": 1e6 / land_wall / 60,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "uptime": uptime,
    }


def print_exploration_figures(figures: dict) -> None:
    """One paragraph of the exploration training figures."""
    print(
        f"joint exploration training ({figures['exploration_train_threads']} torch thread(s)): "
        f"{figures['exploration_train_steps_per_s']:,.0f} env-steps/s vs landmark task "
        f"{figures['landmark_train_steps_per_s_same_run']:,.0f} in the same run: "
        f"{figures['exploration_train_ratio']:.2f}x the time per step "
        f"({figures['exploration_train_ratio_cpu']:.2f}x per CPU-second); 1e6 steps "
        f"{figures['exploration_1e6_steps_min']:.1f} min vs {figures['landmark_1e6_steps_min_same_run']:.1f} min; "
        f"load {figures['load_average_before'][0]:.2f} -> {figures['load_average_after'][0]:.2f}"
    )


def print_mujoco_figures(figures: dict) -> None:
    """The MuJoCo env's figures: steps/s per preset, the bare render loop's frames/s, the share outside it."""
    from sim.mujoco.fidelity import PRESETS

    bare, share = figures["bare_render_frames_per_s"], figures["render_share"]
    rates = ", ".join(
        f"{name} {figures[name]:,.0f} steps/s ({share[name]['outside_render']:.0%} outside the render, "
        f"{share[name]['step_over_render']:.2f}x its time)"
        for name in PRESETS
    )
    print(
        f"MuJoCo env, 5 landmarks, 100 px: {rates}; bare render loop (mjr_render + mjr_readPixels): "
        f"depth+seg {bare['depth_seg']:,.0f} frames/s ({bare['depth_seg_whole_ground']:,.0f} over the whole ground), "
        f"RGB {bare['rgb']:,.0f}; realistic in {figures['processes']} processes: "
        f"{figures['realistic_aggregate']:,.0f} steps/s ({figures['speedup']:.2f}x one); "
        f"load {figures['load_before'][0]:.2f} -> {figures['load_after'][0]:.2f}"
    )


def committed_settings() -> PPOSettings:
    """The settings the committed models were trained with: ``scripts/sweeps/pretrained.toml``'s PPO-att family's.

    Raises:
        ValueError: If the sweep file cannot be read.

    """
    from policies.experiments.train_pretrained import SWEEP_FILE
    from policies.sweeps import load_sweep

    return next(t for t in load_sweep(SWEEP_FILE).trials if t.family == "ppo-att").settings()


def time_to_quality_figures(
    settings: PPOSettings, target: QualityTarget, key: str = "time_to_paper_reward", seed: int = 0
) -> dict[str, Any]:
    """The JSON figures of one time-to-quality run of PPO-att at 5 landmarks with ``settings``.

    Args:
        settings: The settings measured (their ``eval_every`` resolves the crossing).
        target: The reward to reach and the step cap.
        key: Prefix of the keys: ``<key>_s`` (training wall seconds to the target,
            validations excluded; None if not reached), ``<key>_steps``, ``<key>_cpu_s``,
            ``<key>_wall_s`` (validations included) and ``<key>`` (the whole result:
            settings, curve, load).
        seed: Training seed.

    """
    result = measure(settings, target, seed=seed)
    return {
        f"{key}_s": result["time_to_target_s"],
        f"{key}_steps": result["steps_to_target"],
        f"{key}_cpu_s": result["time_to_target_cpu_s"],
        f"{key}_wall_s": result["time_to_target_wall_s"],
        key: result,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks and print (and optionally write) the figures; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    p.add_argument("--env-steps", type=int, default=200_000, help="steps for the environment-only figures")
    p.add_argument("--train-steps", type=int, default=100_000, help="steps of the default training")
    p.add_argument("--paper-steps", type=int, default=10_240, help="steps of the paper-setup training")
    p.add_argument("--mujoco-steps", type=int, default=300, help="steps of the MuJoCo env (0 skips it)")
    p.add_argument(
        "--exploration-steps",
        type=int,
        default=None,
        help="steps of each joint exploration and landmark training, run twice each "
        "(default: --train-steps; 0 skips them)",
    )
    p.add_argument("--exploration-threads", type=int, default=1, help="torch threads of those trainings (default 1)")
    ttq = p.add_argument_group("time to quality (the paper's reward, PPO-att at 5 landmarks)")
    ttq.add_argument("--skip-time-to-quality", action="store_true", help="leave the time to quality out")
    ttq.add_argument("--only-time-to-quality", action="store_true", help="measure the time to quality alone")
    ttq.add_argument(
        "--ttq-max-steps", type=int, default=1_000_000, help="step cap: past it the time is null (default 1e6)"
    )
    ttq.add_argument(
        "--ttq-eval-every", type=int, default=10_240, help="steps between validations (default 10240: 5 rollouts)"
    )
    ttq.add_argument("--ttq-target", type=float, default=None, help="validation reward to reach (default 30.27)")
    ttq.add_argument(
        "--ttq-threads", type=int, default=None, help="torch threads of those trainings (default: the settings')"
    )
    ttq.add_argument(
        "--ttq-baseline",
        action="store_true",
        help="also measure the committed models' settings right after (key time_to_paper_reward_committed_*)",
    )
    args = p.parse_args(argv)
    try:
        target = _ttq_target(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json is not None:
        try:
            ensure_writable_dir(args.json.parent if str(args.json.parent) else Path("."))
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    threads = torch.get_num_threads()
    if args.only_time_to_quality:
        figures = _time_to_quality(args, target, threads)
    else:
        figures = _throughput(args, threads)
        if not args.skip_time_to_quality:
            figures.update(_time_to_quality(args, target, threads))
    if args.json is not None:
        atomic_write_json(args.json, figures)
        print(f"figures written to {args.json}")
    else:
        shown = ("default_settings", "time_to_paper_reward", "time_to_paper_reward_committed")
        print(json.dumps({k: v for k, v in figures.items() if k not in shown}, indent=2))
    return 0


def _ttq_target(args: argparse.Namespace) -> QualityTarget:
    """The time-to-quality target of the flags (checked before anything runs)."""
    if args.ttq_eval_every <= 0:
        raise ValueError(f"--ttq-eval-every must be a positive integer, got {args.ttq_eval_every}")
    if args.ttq_threads is not None and args.ttq_threads < 0:
        raise ValueError(f"--ttq-threads must be an integer >= 0, got {args.ttq_threads}")
    reward = PAPER_REWARD if args.ttq_target is None else args.ttq_target
    return QualityTarget(reward=reward, max_steps=args.ttq_max_steps)


def _time_to_quality(args: argparse.Namespace, target: QualityTarget, threads: int) -> dict[str, Any]:
    """The time-to-quality figures of the default settings (and, with ``--ttq-baseline``, the committed ones).

    Both get ``--ttq-threads`` torch threads (default: the default settings'), so they
    differ only in their PPO settings.
    """
    runs = [("time_to_paper_reward", "default settings", PPOSettings())]
    if args.ttq_baseline:
        runs.append(("time_to_paper_reward_committed", "committed models' settings", committed_settings()))
    torch_threads = PPOSettings().torch_threads if args.ttq_threads is None else args.ttq_threads
    figures: dict[str, Any] = {}
    for key, label, settings in runs:
        settings = replace(settings, eval_every=args.ttq_eval_every, torch_threads=torch_threads)
        figures.update(time_to_quality_figures(settings, target, key))
        torch.set_num_threads(threads)
        print(f"time to quality, PPO-att at 5 landmarks, {label}: {summary(figures[key])}")
    return figures


def _throughput(args: argparse.Namespace, threads: int) -> dict[str, Any]:
    """The throughput figures 1-4 of the module docstring."""
    batched, single = env_throughput(8, args.env_steps, n_envs=64)
    print(
        f"env only, 8 landmarks: batched {batched:,.0f} steps/s, gymnasium env {single:,.0f} steps/s "
        f"({batched / single:.1f}x)"
    )
    paper = train_throughput(PAPER_SETTINGS, args.paper_steps, paper_env=True)
    torch.set_num_threads(threads)
    default = train_throughput(PPOSettings(), args.train_steps, paper_env=False)
    torch.set_num_threads(threads)
    print(
        f"PPO-att training, 5 landmarks: default {default:,.0f} env-steps/s, paper setup {paper:,.0f} "
        f"env-steps/s, ratio {default / paper:.1f}x"
    )
    figures = landmark_figures(batched, single, default, paper)
    figures.update(twin_figures(args.env_steps))
    print(
        f"batched env, 5 landmarks, square FoV: paper sensor {figures['twin_vec_env_steps_per_s']['paper']:,} "
        f"steps/s; twins (ratio to it): {figures['twin_vs_paper_vec_env']}"
    )
    if args.mujoco_steps > 0:
        try:
            from sim.mujoco.benchmark import benchmark_mujoco_presets
        except ImportError as exc:
            print(f"MuJoCo environment not available: {exc}")
        else:
            figures["mujoco_env_steps_per_s"] = mujoco = benchmark_mujoco_presets(args.mujoco_steps)
            print_mujoco_figures(mujoco)
            from policies.experiments.render_dataset import bench as dataset_bench

            figures["dataset_frames_per_s"] = dataset = dataset_bench()
            print(f"dataset export (RGB + depth + segmentation, encode, write; one process), frames/s: {dataset}")
    exploration_steps = args.train_steps if args.exploration_steps is None else args.exploration_steps
    if exploration_steps > 0:
        figures.update(exploration_train_figures(exploration_steps, args.exploration_threads))
        torch.set_num_threads(threads)
        print_exploration_figures(figures)
    return figures
