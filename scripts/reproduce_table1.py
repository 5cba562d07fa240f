"""Reproduce the paper's Table I, with the planning baselines, on fixed test episodes.

Every method runs every configuration of the episode file, without and with
motion noise, on the same episodes and seeds (SPEC §3: episode i always uses
noise seed EVAL_SEED + i). Learned methods follow the protocol (the three seed
models run 10 episodes each, deterministic actions); a planner is a single
seeded actor over all episodes of a configuration, batched.

Methods:
    ppo-att, ppo-mlp              the pretrained policies (trained without noise)
    ppo-att-noise, ppo-mlp-noise  the same networks trained with motion noise 0.2
    ppo-att-prior                 PPO-att trained with one well-known landmark in half the episodes
    icr                           iCR-landmark: open-loop gradient ascent from the initial estimates
    icr-online                    iCR re-planned every step over the remaining horizon
    oracle                        open-loop CEM planner that knows the true landmarks (the ceiling)
    greedy, random                floor rows

Writes ``DIR/results.json`` (one row per method, noise setting and configuration
with ``method``, ``landmarks``, ``motion_noise``, ``reward_mean``, ``reward_std``,
``mae``, ``decision_ms`` and per-episode values) and ``DIR/table.md`` (a Table I
layout and a long table beside the paper's values), both only once everything ran.

``decision_ms`` is the wall time of one decision for one robot: the actor driven
with a batch of one episode over the first ``--timing-episodes`` episodes; for the
open-loop planners it is the plan's time spread over the horizon's decisions.
``decision_ms_batched`` is the same time amortized over the batched protocol run.

Examples:
    python scripts/reproduce_table1.py --episodes policies/pretrained/episodes.json --out outputs/table1
    python scripts/reproduce_table1.py --out /tmp/t1 --landmarks 3 --methods random greedy icr --episodes-limit 3

"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.evaluation import (
    EPISODES_FILE,
    LEARNED_METHODS,
    PAPER_TABLE,
    PRETRAINED_DIR,
    SEEDS,
    EpisodeResult,
    EpisodeSet,
    checkpoint_path,
    episode_seeds,
    evaluate_actors,
    load_episode_file,
    load_policy,
    markdown_table,
    model_actor,
    protocol_chunks,
    result_row,
    run_batch,
    save_trajectory_figure,
)
from policies.planners import PLANNERS, CEMConfig, ICRConfig, make_planner
from sim.io import atomic_write_json, atomic_write_text, ensure_writable_dir
from sim.landmark_env import observation_space

LEARNED = LEARNED_METHODS

METHODS: tuple[str, ...] = LEARNED + PLANNERS
"""Every method of the table, in table order."""

DEFAULT_MOTION_NOISE = 0.2
"""SPEC §1: motion noise std of the "w/ noise" rows, metres per axis per step."""

NOISE_ROWS = {
    "both": lambda std: (0.0, std),
    "without": lambda std: (0.0,),
    "with": lambda std: (std,),
}
"""``--noise`` choice -> the motion noise std of each row, given the ``--motion-noise`` value."""

PAPER_NAMES = {"ppo-att": "ppo-att", "ppo-mlp": "ppo-mlp", "icr": "iCR-landmark"}
"""Our method names that have a row in the paper's Table I, and that row's key in PAPER_TABLE."""


@dataclass(frozen=True)
class Job:
    """One row of the table to compute.

    Attributes:
        method: Method name.
        episode_set: The configuration's episodes (already limited).
        motion_noise: Motion noise std of this row, metres per axis per step.

    """

    method: str
    episode_set: EpisodeSet
    motion_noise: float


def positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def icr_config(args: argparse.Namespace) -> ICRConfig:
    """The iCR settings of the command line."""
    return ICRConfig(args.icr_iterations, args.icr_step, args.icr_online_iterations)


def cem_config(args: argparse.Namespace) -> CEMConfig:
    """The oracle's CEM settings of the command line."""
    return CEMConfig(samples=args.cem_samples, iterations=args.cem_iterations, populations=args.cem_populations)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="episode file (SPEC §3 schema)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS), help="methods (default: all)")
    p.add_argument("--landmarks", type=int, nargs="+", default=None, help="configurations (default: all in file)")
    p.add_argument(
        "--motion-noise",
        type=float,
        default=DEFAULT_MOTION_NOISE,
        help="std of the 'w/ noise' rows, m per axis per step (default 0.2)",
    )
    p.add_argument(
        "--noise",
        choices=["both", "without", "with"],
        default="both",
        help="which rows to run: without and with motion noise (default), or only one of them",
    )
    p.add_argument("--checkpoints", type=Path, default=PRETRAINED_DIR, help="root of <model>/n<N>/seed<S>/model.zip")
    p.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="seed models (default 0 10 100)")
    p.add_argument(
        "--skip-missing",
        action="store_true",
        help="leave out learned methods whose checkpoints are missing (default: exit 2)",
    )
    p.add_argument("--planner-seed", type=int, default=0, help="seed of the planners' random initial controls")
    p.add_argument("--icr-iterations", type=positive_int, default=ICRConfig.iterations)
    p.add_argument("--icr-step", type=float, default=ICRConfig.step_size, help="iCR ascent step, m² per nat")
    p.add_argument("--icr-online-iterations", type=positive_int, default=ICRConfig.online_iterations)
    p.add_argument("--cem-samples", type=positive_int, default=CEMConfig.samples)
    p.add_argument("--cem-iterations", type=positive_int, default=CEMConfig.iterations)
    p.add_argument("--cem-populations", type=positive_int, default=CEMConfig.populations)
    p.add_argument("--episodes-limit", type=positive_int, default=None, help="only the first K episodes per config")
    p.add_argument("--timing-episodes", type=positive_int, default=3, help="episodes timed with a batch of one")
    p.add_argument("--figures", action="store_true", help="also save trajectory figures (noise-free rows)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    return p.parse_args(argv)


def plan_jobs(args: argparse.Namespace) -> tuple[list[Job], dict[tuple[str, int], list[Any]], list[str]]:
    """Validate everything and load the checkpoints before any episode runs.

    Returns:
        ``(jobs, models, skipped)``: the rows to compute, the loaded seed models
        per (method, landmarks), and notes on what ``--skip-missing`` left out.

    Raises:
        ValueError: For bad numbers, a bad episode file, a missing configuration
            or (without ``--skip-missing``) a missing or unusable checkpoint.

    """
    if not (math.isfinite(args.motion_noise) and args.motion_noise > 0):
        raise ValueError(f"--motion-noise must be a finite number > 0, got {args.motion_noise}")
    icr_config(args)
    cem_config(args)
    sets = load_episode_file(args.episodes)
    if args.landmarks:
        missing = sorted(set(args.landmarks) - set(sets))
        if missing:
            raise ValueError(f"{args.episodes} has no configuration for {missing} landmarks; it has {sorted(sets)}")
        sets = {n: sets[n] for n in dict.fromkeys(args.landmarks)}
    if args.episodes_limit:
        sets = {
            n: EpisodeSet(s.n_landmarks, s.horizon, s.bound, s.episodes[: args.episodes_limit]) for n, s in sets.items()
        }
    methods = [m for m in METHODS if m in args.methods]
    models: dict[tuple[str, int], list[Any]] = {}
    skipped: list[str] = []
    for method in methods:
        if method not in LEARNED:
            continue
        for n, episode_set in sets.items():
            paths = [checkpoint_path(method, n, s, args.checkpoints) for s in args.seeds]
            absent = [p for p in paths if not p.is_file()]
            if absent:
                if args.skip_missing:
                    skipped.append(f"{method} n={n}: missing {', '.join(map(str, absent))}")
                    continue
                raise ValueError(
                    f"checkpoint {absent[0]} does not exist (train it with scripts/train.py, "
                    f"or pass --skip-missing / leave {method} out of --methods)"
                )
            space = observation_space(episode_set.task())
            models[(method, n)] = [load_policy(p, space) for p in paths]
    jobs = [
        Job(method, episode_set, noise)
        for n, episode_set in sets.items()
        for method in methods
        if method not in LEARNED or (method, n) in models
        for noise in NOISE_ROWS[args.noise](args.motion_noise)
    ]
    if not jobs:
        raise ValueError("nothing to run: every selected method was left out (see --skip-missing)")
    return jobs, models, skipped


def run_job(job: Job, models: dict, args: argparse.Namespace) -> tuple[list[EpisodeResult], float]:
    """Run one row: the protocol run, then the single-robot timing runs.

    Returns:
        ``(results in episode order, mean wall time per single-robot decision in seconds)``.

    """
    es = job.episode_set
    task = es.task(motion_noise=job.motion_noise)
    icr = icr_config(args)
    cem = cem_config(args)
    timed = range(min(args.timing_episodes, len(es.episodes)))
    if job.method in LEARNED:
        actors = [model_actor(m) for m in models[(job.method, es.n_landmarks)]]
        results = evaluate_actors(actors, es, task)
        # Episode i's single-robot run uses the seed model the protocol gives it.
        chunks = protocol_chunks(len(es.episodes), len(actors))
        owner = {i: k for k, chunk in enumerate(chunks) for i in chunk}
        timing = [run_batch(actors[owner[i]], task, [es.episodes[i]], episode_seeds([i]))[0] for i in timed]
    else:

        def planner(episodes: list[dict]) -> Any:
            return make_planner(job.method, task, episodes, seed=args.planner_seed, icr=icr, cem=cem)

        results = run_batch(planner(es.episodes), task, es.episodes, episode_seeds(range(len(es.episodes))))
        timing = [run_batch(planner([es.episodes[i]]), task, [es.episodes[i]], episode_seeds([i]))[0] for i in timed]
    return results, float(np.mean([r.decision_s for r in timing]))


def table_row(job: Job, results: list[EpisodeResult], single_s: float) -> dict[str, Any]:
    """The results.json row: :func:`result_row` with ``method`` and both decision times."""
    row = result_row(job.method, job.episode_set.n_landmarks, job.motion_noise, results)
    row["method"] = row.pop("model")
    row["decision_ms_batched"] = row.pop("decision_ms")
    row["decision_ms"] = round(1e3 * single_s, 4)
    row["n_episodes"] = len(results)
    order = ["method", "landmarks", "motion_noise", "reward_mean", "reward_std", "mae", "decision_ms"]
    return {k: row[k] for k in order} | {k: v for k, v in row.items() if k not in order}


def wide_table(rows: list[dict]) -> str:
    """Table I layout: a line per method and noise setting, a column per landmark count, paper lines beside."""
    counts = sorted({r["landmarks"] for r in rows})
    head = "| method | noise | " + " | ".join(f"{n} landmarks: reward, MAE" for n in counts) + " | decision ms |"
    lines = [head, "| --- | --- |" + " --- |" * (len(counts) + 1)]
    cells = {(r["method"], r["motion_noise"] > 0, r["landmarks"]): r for r in rows}
    for method in dict.fromkeys(r["method"] for r in rows):
        for noisy in (False, True):
            found = [cells.get((method, noisy, n)) for n in counts]
            if not any(found):
                continue
            ours = [f"{r['reward_mean']:.2f} ± {r['reward_std']:.2f}, {r['mae']:.2f}" if r else "—" for r in found]
            ms = " / ".join(f"{r['decision_ms']:.3g}" if r else "—" for r in found)
            lines.append(f"| {method} | {'w/' if noisy else 'w/o'} | " + " | ".join(ours) + f" | {ms} |")
            paper = PAPER_TABLE.get((PAPER_NAMES.get(method, ""), noisy))
            if paper:
                cols = [
                    f"{paper[n][0]:.2f} ± {paper[n][1]:.2f}, {paper[n][2]:.2f}" if n in paper else "—" for n in counts
                ]
                lines.append(f"| *paper* | {'w/' if noisy else 'w/o'} | " + " | ".join(cols) + " | |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    started = time.perf_counter()
    try:
        jobs, models, skipped = plan_jobs(args)
        out = ensure_writable_dir(args.out)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    for note in skipped:
        print(f"skipped: {note}", file=sys.stderr)
    rows, figures = [], []
    for k, job in enumerate(jobs, 1):
        t0 = time.perf_counter()
        results, single_s = run_job(job, models, args)
        row = table_row(job, results, single_s)
        rows.append(row)
        if args.figures and job.motion_noise == 0:
            figures.append((job, results))
        print(
            f"[{k:>3}/{len(jobs)}] {job.method:>13} n={job.episode_set.n_landmarks} noise={job.motion_noise:g}: "
            f"reward {row['reward_mean']:6.2f} ± {row['reward_std']:5.2f}  MAE {row['mae']:.3f}  "
            f"{row['decision_ms']:8.3f} ms/decision  ({time.perf_counter() - t0:.1f} s)",
            flush=True,
        )
    runtime = time.perf_counter() - started
    document = {
        "command": shlex.join(["scripts/reproduce_table1.py", *(sys.argv[1:] if argv is None else argv)]),
        "runtime_s": round(runtime, 1),
        "episodes_file": str(args.episodes),
        "settings": {
            "icr": asdict(icr_config(args)),
            "cem": asdict(cem_config(args)),
            "planner_seed": args.planner_seed,
            "model_seeds": args.seeds,
            "timing_episodes": args.timing_episodes,
            "torch_threads": args.threads,
        },
        "skipped": skipped,
        "results": rows,
    }
    table = (
        f"Reward mean ± std over the episodes, MAE (m); decision ms per landmark count. Runtime {runtime:.0f} s.\n\n"
        + wide_table(rows)
        + "\n"
        + markdown_table(rows, method_key="method", extra_columns=[("decision ms", "decision_ms", ".3f")])
    )
    for job, results in figures:
        n = job.episode_set.n_landmarks
        save_trajectory_figure(
            out / f"trajectories_{job.method}_n{n}.png", results, job.episode_set.task(), f"{job.method}, {n} landmarks"
        )
    atomic_write_json(out / "results.json", document)
    atomic_write_text(out / "table.md", table)
    print(f"wrote {out / 'results.json'} and {out / 'table.md'} in {runtime:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
