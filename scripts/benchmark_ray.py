"""Scale-out figures: sharded evaluation on 1 vs 2 Ray workers, and a sweep's overhead over train.py.

1. ``reproduce_table1.py`` and ``transfer_eval.py`` in this process on one local Ray
   cluster (workers warmed up first): serially without Ray, then with 1 and with 2
   workers; the speedup is 1 worker's time over 2 workers'. Each run is also checked
   to write the serial run's ``results.json`` bytes.
2. A sweep of ``--trials`` trials of ``--trial-steps`` steps each with
   ``scripts/sweep.py --workers 1`` (a subprocess, its cluster start included) vs the
   same trials one after the other with ``scripts/train.py``; the overhead is the
   sweep's extra wall time over the train.py total. ``--workers 2`` is timed too.

Prints the figures with the load average before and after, and writes them to
``--json``. The machine's cores bound what 2 workers can gain; on a shared machine
the load average says how much of them the run had.

Usage:
    python scripts/benchmark_ray.py --json outputs/bench_ray.json
    python scripts/benchmark_ray.py --skip-sweep --table1-episodes 10 --transfer-landmarks 5
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from policies.experiments import cli, table1, transfer
from policies.experiments.scaling import load, timed_runs

import active_perception_ray

ROOT = Path(__file__).resolve().parent.parent


class ClusterBackend:
    """The already started cluster with a fixed number of workers (no flags)."""

    flags: tuple[str, ...] = ()

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def add_flags(self, parser: argparse.ArgumentParser) -> None:
        pass

    @contextmanager
    def executor(self, args: argparse.Namespace) -> Iterator[cli.Executor]:
        yield lambda fn, items: active_perception_ray.ray_map(fn, items, self.workers)


def warm_up() -> None:
    """Import the experiments in as many workers as the cluster has CPUs, so no timed run pays for it."""
    import ray

    def warm(_: int) -> int:
        import policies.experiments.table1
        import policies.experiments.transfer  # noqa: F401

        time.sleep(2.0)
        return os.getpid()

    pids = active_perception_ray.ray_map(warm, list(range(int(ray.cluster_resources().get("CPU", 1)))), None)
    print(f"warmed up {len(set(pids))} workers", flush=True)


def sweep_overhead(trials: int, steps: int, work: Path) -> dict[str, Any]:
    """A sweep on Tune (1 and 2 workers) vs the same trials one by one with train.py, wall seconds."""
    from policies.sweeps import load_sweep

    config = work / "bench.toml"
    config.write_text(
        f'[sweep]\nname = "bench"\nsteps = {steps}\n[ppo]\ntorch_threads = 1\neval_every = {steps // 2}\n'
        f'checkpoint_every = {steps // 2}\neval_episodes = 50\n[[family]]\nname = "att"\nmodel = "ppo-att"\n'
        f"landmarks = 5\nseeds = {list(range(trials))}\n"
    )
    env = {**os.environ, "RAY_DEDUP_LOGS": "0"}
    figures: dict[str, Any] = {"trials": trials, "trial_steps": steps}
    start = time.perf_counter()
    for trial in load_sweep(config).trials:
        args = trial.train_args(work / "train" / trial.name)
        subprocess.run(
            [sys.executable, str(ROOT / "scripts/train.py"), *args], check=True, env=env, capture_output=True
        )
    figures["train_py_s"] = round(time.perf_counter() - start, 2)
    print(f"sweep: train.py one by one {figures['train_py_s']:.1f} s", flush=True)
    for workers in (1, 2):
        start = time.perf_counter()
        out = work / f"sweep{workers}"
        subprocess.run(
            [sys.executable, str(ROOT / "scripts/sweep.py"), str(config), "--out", str(out), "--workers", str(workers)],
            check=True, env=env, capture_output=True,
        )  # fmt: skip
        figures[f"sweep_workers{workers}_s"] = round(time.perf_counter() - start, 2)
        print(f"sweep: --workers {workers} {figures[f'sweep_workers{workers}_s']:.1f} s", flush=True)
    figures["overhead_workers1"] = round(figures["sweep_workers1_s"] / figures["train_py_s"] - 1, 4)
    figures["speedup_workers2_vs_train_py"] = round(figures["train_py_s"] / figures["sweep_workers2_s"], 3)
    # The training loop's own wall time per trial (its manifest) against each command's total: what
    # is left is the command's cost outside training (interpreter, imports, Ray, Tune), robust to a
    # load that changes between the runs.
    trials = load_sweep(config).trials
    for label, root in (("train_py", work / "train"), ("sweep_workers1", work / "sweep1" / "runs")):
        walls = [json.loads((root / t.name / "manifest.json").read_text())["wall_time_s"] for t in trials]
        figures[f"{label}_training_s"] = round(sum(walls), 1)
        figures[f"{label}_outside_training_s"] = round(figures[f"{label}_s"] - sum(walls), 1)
    figures["sweep_extra_cost_vs_train_py_s"] = round(
        figures["sweep_workers1_outside_training_s"] - figures["train_py_outside_training_s"], 1
    )
    return figures


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    p.add_argument("--table1-methods", nargs="+", default=list(table1.METHODS), help="default: all (Table I)")
    p.add_argument("--table1-landmarks", type=int, nargs="+", default=[3, 5, 8])
    p.add_argument("--table1-episodes", type=int, default=30, help="episodes per configuration")
    p.add_argument("--transfer-landmarks", type=int, nargs="+", default=[3, 5, 8])
    p.add_argument("--transfer-episodes", type=int, default=30, help="MuJoCo episodes per configuration")
    p.add_argument("--trials", type=int, default=2, help="sweep trials")
    p.add_argument("--trial-steps", type=int, default=400_000, help="environment steps per sweep trial")
    p.add_argument("--skip-sweep", action="store_true")
    p.add_argument("--skip-eval", action="store_true")
    args = p.parse_args(argv)
    results: dict[str, Any] = {"cores": os.cpu_count(), "load_before": load()}
    print(f"cores {os.cpu_count()}, load average {results['load_before']}", flush=True)
    work = Path(tempfile.mkdtemp(prefix="bench-ray-"))
    try:
        if not args.skip_eval:
            ray = active_perception_ray.init()
            try:
                warm_up()
                workers = {1: ClusterBackend(1), 2: ClusterBackend(2)}
                results["table1"] = timed_runs(
                    "reproduce_table1",
                    table1.main,
                    ["--methods", *args.table1_methods, "--landmarks", *map(str, args.table1_landmarks),
                     "--episodes-limit", str(args.table1_episodes), "--skip-missing"],
                    work / "table1",
                    workers,
                )  # fmt: skip
                results["transfer"] = timed_runs(
                    "transfer_eval",
                    transfer.main,
                    ["--landmarks", *map(str, args.transfer_landmarks), "--limit", str(args.transfer_episodes)],
                    work / "transfer",
                    workers,
                )  # fmt: skip
                mj = results["transfer"]
                results["transfer"]["serial_s_per_episode"] = round(
                    mj["serial_s"] / (args.transfer_episodes * len(args.transfer_landmarks)), 3
                )
            finally:
                ray.shutdown()
        if not args.skip_sweep:
            results["sweep"] = sweep_overhead(args.trials, args.trial_steps, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    results["load_after"] = load()
    print(json.dumps(results, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except cli.BackendError as exc:  # Ray missing or unreachable: one line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
