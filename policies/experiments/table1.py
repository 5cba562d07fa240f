"""The paper's Table I, with the planning baselines, on fixed test episodes.

Every method runs every configuration of the episode file, without and with
motion noise, on the same episodes and seeds (docs/METHOD.md §6: episode i always
uses noise seed EVAL_SEED + i). Learned methods follow the protocol (the three seed
models run 10 episodes each, deterministic actions); a planner is a single
seeded actor over all episodes of a configuration, batched.

Methods:
    ppo-att, ppo-mlp              the pretrained policies (trained without noise)
    ppo-att-noise, ppo-mlp-noise  the same networks trained with motion noise 0.2
    ppo-att-prior                 PPO-att trained with one well-known landmark in half the episodes
    ppo-att-any                   one PPO-att per seed for every count (trained on 2 to 12 landmarks)
    icr                           iCR-landmark: open-loop gradient ascent from the initial estimates
    icr-best                      the same, best of K restarts with the sweep's settings (planners.ICR_BEST)
    icr-online                    iCR re-planned every step over the remaining horizon
    oracle                        open-loop CEM planner that knows the true landmarks (the ceiling)
    greedy, random                floor rows

Writes, once everything ran, ``DIR/results.json`` (the command, the settings and one
row per method, noise setting and configuration with ``method``, ``landmarks``,
``motion_noise``, ``reward_mean``, ``reward_std``, ``mae``, ``n_episodes`` and
per-episode values: seeded numbers only, so a rerun is byte-identical),
``DIR/timings.json`` (the runtime and per row ``decision_ms`` and
``decision_ms_batched``) and ``DIR/table.md`` (a Table I layout and a long table beside
the paper's values, with the decision times).

``decision_ms`` is the wall time of one decision for one robot: the actor driven
with a batch of one episode over the first ``--timing-episodes`` episodes; for the
open-loop planners it is the plan's time spread over the horizon's decisions.
``decision_ms_batched`` is the same time amortized over the batched protocol run.

The work splits into :class:`Shard` s: a learned row into one per seed model (its
share of the episodes, batched, and the timing runs of its episodes), a planner's row
into one (a planner is one seeded actor over the whole batch, so its share cannot be
split without changing its numbers). :func:`plan_shards`, :func:`run_shard` and
:func:`merge` are the whole run, serial or (``--workers N``) on Ray, with the same
``results.json``.

Why one module: every method of Table I runs through the same plan, shard and merge
functions and the same table writer, so splitting them would split one protocol.

Examples:
    python scripts/reproduce_table1.py --episodes policies/pretrained/episodes.json --out outputs/table1
    python scripts/reproduce_table1.py --out /tmp/t1 --landmarks 3 --methods random greedy icr --episodes-limit 3

"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.checkpoints import (
    LEARNED_METHODS,
    SEEDS,
    MissingCheckpointError,
    family_paths,
    load_family,
    load_policy,
)
from policies.episodes import (
    EPISODES_FILE,
    PRETRAINED_DIR,
    EpisodeSet,
    check_episodes,
    episode_seeds,
    load_episode_file,
    protocol_chunks,
    select_configurations,
)
from policies.experiments import cli
from policies.planners import ICR_BEST, PLANNERS, CEMConfig, ICRConfig, make_planner
from policies.reporting import (
    PAPER_NAMES,
    PAPER_TABLE,
    decision_ms,
    paper_comparison_table,
    result_row,
    save_trajectory_figure,
    timing_row,
)
from policies.rollouts import EpisodeResult, model_actor, run_batch
from sim.config import TaskConfig
from sim.io import atomic_write_json, atomic_write_text
from sim.landmark_env import observation_space
from sim.markdown import Column, markdown_table

LEARNED = LEARNED_METHODS

METHODS: tuple[str, ...] = LEARNED + PLANNERS
"""Every method of the table, in table order."""

DEFAULT_MOTION_NOISE = 0.2
"""docs/METHOD.md §1: motion noise std of the "w/ noise" rows, metres per axis per step."""

NOISE_ROWS = {
    "both": lambda std: (0.0, std),
    "without": lambda std: (0.0,),
    "with": lambda std: (std,),
}
"""``--noise`` choice -> the motion noise std of each row, given the ``--motion-noise`` value."""

RESULT_ORDER = ("method", "landmarks", "motion_noise", "reward_mean", "reward_std", "sensed_reward_mean", "mae")
"""Leading keys of a results row, in file order."""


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


@dataclass
class Plan:
    """Everything a run needs, validated and loaded.

    Attributes:
        jobs: The rows to compute, in table order.
        models: The seed models' checkpoints per (method, landmarks), each checked loadable.
        skipped: Notes on what ``--skip-missing`` left out.

    """

    jobs: list[Job]
    models: dict[tuple[str, int], list[Path]]
    skipped: list[str]


@dataclass(frozen=True)
class Shard:
    """A part of one row that a worker runs on its own (picklable, self-contained).

    Attributes:
        job: Index of its :class:`Job` in the plan.
        method: Method name.
        task: The row's task (its motion noise included).
        indices: The episodes of the row it runs, in order.
        episodes: Their layouts.
        timed: Those of ``indices`` also run with a batch of one for the decision time.
        checkpoint: The seed model of a learned method's share (None for a planner).
        icr: iCR settings.
        cem: The oracle's CEM settings.
        planner_seed: Seed of the planners' initial controls.
        threads: Torch threads of the process that runs it.

    """

    job: int
    method: str
    task: TaskConfig
    indices: range
    episodes: tuple[dict[str, Any], ...]
    timed: tuple[int, ...]
    checkpoint: Path | None
    icr: ICRConfig
    cem: CEMConfig
    planner_seed: int
    threads: int


@dataclass
class ShardResult:
    """What a shard returns: its episodes' results, its timing runs' decision times, its wall time.

    Attributes:
        results: One per episode of the shard, in order.
        single_s: Wall time per single-robot decision of each timing run, seconds.
        wall_s: The shard's wall time, seconds.

    """

    results: list[EpisodeResult]
    single_s: list[float]
    wall_s: float


def icr_config(args: argparse.Namespace) -> ICRConfig:
    """The iCR settings of the command line."""
    return ICRConfig(args.icr_iterations, args.icr_step, args.icr_online_iterations)


def cem_config(args: argparse.Namespace) -> CEMConfig:
    """The oracle's CEM settings of the command line."""
    return CEMConfig(samples=args.cem_samples, iterations=args.cem_iterations, populations=args.cem_populations)


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    p = cli.Parser(
        prog="reproduce_table1.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="episode file (docs/METHOD.md §6 schema)")
    p.add_argument("--out", type=Path, required=True, help="output folder (replaced as a whole)")
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS), help="methods (default: all)")
    p.add_argument("--landmarks", type=cli.positive_int, nargs="+", default=None, help="configurations (default: all)")
    p.add_argument(
        "--motion-noise",
        type=cli.positive_float,
        default=DEFAULT_MOTION_NOISE,
        help="std of the 'w/ noise' rows, m per axis per step, > 0 (default 0.2)",
    )
    p.add_argument(
        "--noise",
        choices=["both", "without", "with"],
        default="both",
        help="which rows to run: without and with motion noise (default), or only one of them",
    )
    p.add_argument("--checkpoints", type=Path, default=PRETRAINED_DIR, help="root of <model>/n<N>/seed<S>/model.zip")
    p.add_argument("--seeds", type=cli.non_negative_int, nargs="+", default=list(SEEDS), help="seed models")
    p.add_argument(
        "--skip-missing",
        action="store_true",
        help="leave out learned methods whose checkpoints are missing (default: exit 2)",
    )
    p.add_argument(
        "--planner-seed", type=cli.non_negative_int, default=0, help="seed of the planners' initial controls"
    )
    p.add_argument("--icr-iterations", type=cli.positive_int, default=ICRConfig.iterations)
    p.add_argument("--icr-step", type=cli.positive_float, default=ICRConfig.step_size, help="iCR step, m² per nat")
    p.add_argument("--icr-online-iterations", type=cli.positive_int, default=ICRConfig.online_iterations)
    p.add_argument("--cem-samples", type=cli.positive_int, default=CEMConfig.samples)
    p.add_argument("--cem-iterations", type=cli.positive_int, default=CEMConfig.iterations)
    p.add_argument("--cem-populations", type=cli.positive_int, default=CEMConfig.populations)
    p.add_argument("--episodes-limit", type=cli.positive_int, default=None, help="only the first K episodes per config")
    p.add_argument("--timing-episodes", type=cli.positive_int, default=3, help="episodes timed with a batch of one")
    p.add_argument("--figures", action="store_true", help="also save trajectory figures (noise-free rows)")
    p.add_argument("--threads", type=cli.positive_int, default=1, help="torch threads")
    return p


def plan_jobs(args: argparse.Namespace) -> Plan:
    """Validate everything and load the checkpoints before any episode runs.

    Raises:
        ValueError: For bad settings, a bad episode file, a missing configuration,
            a broken checkpoint or manifest, or (without ``--skip-missing``) a missing checkpoint.

    """
    icr_config(args)
    cem_config(args)
    sets = select_configurations(load_episode_file(args.episodes), args.landmarks, args.episodes)
    sets = {n: s.limited(args.episodes_limit) for n, s in sets.items()}
    methods = [m for m in METHODS if m in args.methods]
    models: dict[tuple[str, int], list[Any]] = {}
    skipped: list[str] = []
    for method in (m for m in methods if m in LEARNED):
        for n, episode_set in sets.items():
            space = observation_space(episode_set.task())
            try:
                load_family(args.checkpoints, method, n, args.seeds, space)
                models[(method, n)] = family_paths(args.checkpoints, method, n, args.seeds)
            except MissingCheckpointError as exc:
                if not args.skip_missing:
                    hint = f"train it with scripts/train.py, or pass --skip-missing / leave {method} out of --methods"
                    raise MissingCheckpointError(exc.missing, hint) from None
                skipped.append(f"{method} n={n}: missing {', '.join(map(str, exc.missing))}")
    jobs = [
        Job(method, episode_set, noise)
        for n, episode_set in sets.items()
        for method in methods
        if method not in LEARNED or (method, n) in models
        for noise in NOISE_ROWS[args.noise](args.motion_noise)
    ]
    if not jobs:
        raise ValueError("nothing to run: every selected method was left out (see --skip-missing)")
    for job in jobs:
        check_episodes(job.episode_set, job.episode_set.task(motion_noise=job.motion_noise))
    return Plan(jobs, models, skipped)


SHARD_COST_RANK = {"oracle": 0, "icr-online": 1, "icr": 2}
"""Methods whose shards cost the most, most expensive first (the rest follow in table order)."""


def plan_shards(plan: Plan, args: argparse.Namespace) -> list[Shard]:
    """Split the rows of ``plan`` into shards (a learned row by seed model, a planner's whole), costliest first.

    Workers take shards in this order, so the longest (the oracle's, the largest
    configurations') start first and the last ones to finish are short; the results do
    not depend on the order (:func:`merge` puts them back in table order).
    """
    icr, cem = icr_config(args), cem_config(args)
    shards = []
    for j, job in enumerate(plan.jobs):
        es = job.episode_set
        task = es.task(motion_noise=job.motion_noise)
        timed = range(min(args.timing_episodes, len(es.episodes)))
        if job.method in LEARNED:
            paths = plan.models[(job.method, es.n_landmarks)]
            parts = list(zip(paths, protocol_chunks(len(es.episodes), len(paths)), strict=True))
        else:
            parts = [(None, range(len(es.episodes)))]
        for path, chunk in parts:
            if len(chunk):
                episodes = tuple(es.episodes[i] for i in chunk)
                own_timed = tuple(i for i in timed if i in chunk)
                shards.append(
                    Shard(
                        j, job.method, task, chunk, episodes, own_timed, path, icr, cem, args.planner_seed, args.threads
                    )
                )
    return shards


def run_shard(shard: Shard) -> ShardResult:
    """Run one shard: the protocol run of its episodes (batched), then its single-robot timing runs."""
    started = time.perf_counter()
    torch.set_num_threads(shard.threads)
    task, first = shard.task, shard.indices.start
    if shard.checkpoint is not None:
        actor = model_actor(load_policy(shard.checkpoint, observation_space(task)))
        results = run_batch(actor, task, list(shard.episodes), episode_seeds(shard.indices))
        timing = [run_batch(actor, task, [shard.episodes[i - first]], episode_seeds([i]))[0] for i in shard.timed]
    else:

        def planner(episodes: list[dict]) -> Any:
            return make_planner(shard.method, task, episodes, seed=shard.planner_seed, icr=shard.icr, cem=shard.cem)

        episodes = list(shard.episodes)
        results = run_batch(planner(episodes), task, episodes, episode_seeds(shard.indices))
        timing = [
            run_batch(planner([shard.episodes[i - first]]), task, [shard.episodes[i - first]], episode_seeds([i]))[0]
            for i in shard.timed
        ]
    return ShardResult(results, [r.decision_s for r in timing], time.perf_counter() - started)


def merge(jobs: Sequence[Job], shards: Sequence[Shard], partials: Sequence[ShardResult]) -> list[ShardResult]:
    """Each row's results in episode order and its timing runs in shard order, from its shards' results."""
    merged = [ShardResult([], [], 0.0) for _ in jobs]
    for shard, part in sorted(zip(shards, partials, strict=True), key=lambda sp: (sp[0].job, sp[0].indices.start)):
        row = merged[shard.job]
        row.results.extend(part.results)
        row.single_s.extend(part.single_s)
        row.wall_s += part.wall_s
    return merged


def run_job(job: Job, models: dict, args: argparse.Namespace) -> tuple[list[EpisodeResult], float]:
    """Run one row in this process (its shards one after the other).

    Returns:
        ``(results in episode order, mean wall time per single-robot decision in seconds)``.

    """
    plan = Plan([job], models, [])
    shards = plan_shards(plan, args)
    row = merge(plan.jobs, shards, [run_shard(s) for s in shards])[0]
    return row.results, float(np.mean(row.single_s))


def table_row(job: Job, results: list[EpisodeResult]) -> dict[str, Any]:
    """The results.json row: :func:`~policies.reporting.result_row` keyed by ``method``, with ``n_episodes``."""
    row = result_row(job.method, job.episode_set.n_landmarks, job.motion_noise, results)
    row["method"] = row.pop("model")
    row["n_episodes"] = len(results)
    return {k: row[k] for k in RESULT_ORDER if k in row} | {k: v for k, v in row.items() if k not in RESULT_ORDER}


def job_timing(job: Job, results: list[EpisodeResult], single_s: float) -> dict[str, Any]:
    """The timings.json row of a job: single-robot and batched decision times, milliseconds."""
    return timing_row(
        job.method,
        job.episode_set.n_landmarks,
        job.motion_noise,
        decision_ms=round(1e3 * single_s, 4),
        decision_ms_batched=decision_ms(results),
    )


def wide_table(rows: list[dict]) -> str:
    """Table I layout: a line per method and noise setting, a column per landmark count, paper lines beside.

    Rows need ``decision_ms`` (the results rows merged with their timings).
    """
    counts = sorted({r["landmarks"] for r in rows})
    cells = {(r["method"], r["motion_noise"] > 0, r["landmarks"]): r for r in rows}
    lines = []
    for method in dict.fromkeys(r["method"] for r in rows):
        for noisy in (False, True):
            found = [cells.get((method, noisy, n)) for n in counts]
            if not any(found):
                continue
            noise = "w/" if noisy else "w/o"
            ms = " / ".join(f"{r['decision_ms']:.3g}" if r else "—" for r in found)
            lines.append({"method": method, "noise": noise, "ms": ms} | dict(zip(counts, found, strict=True)))
            paper = PAPER_TABLE.get((PAPER_NAMES.get(method, ""), noisy))
            if paper:
                lines.append({"method": "*paper*", "noise": noise, "ms": ""} | {n: paper.get(n) for n in counts})

    def result(n: int) -> Column:
        def text(line: dict) -> str | None:
            r = line[n]
            if r is None:
                return None
            return f"{r[0]:.2f} ± {r[1]:.2f}, {r[2]:.2f}" if isinstance(r, tuple) else _cell(r)

        return Column(f"{n} landmarks: reward, MAE", text)

    columns = [Column("method", "method"), Column("noise", "noise"), *map(result, counts), Column("decision ms", "ms")]
    return markdown_table(columns, lines)


def _cell(row: dict) -> str:
    return f"{row['reward_mean']:.2f} ± {row['reward_std']:.2f}, {row['mae']:.2f}"


def run(
    plan: Plan, args: argparse.Namespace, out: Path, command: str, executor: cli.Executor = cli.serial_map
) -> float:
    """Run the shards of ``plan`` with ``executor`` and write results, timings, table (and figures) into ``out``.

    Returns:
        The runtime, seconds.

    """
    started = time.perf_counter()
    shards = plan_shards(plan, args)
    merged = merge(plan.jobs, shards, executor(run_shard, shards))
    rows, timings, figures = [], [], []
    for k, (job, row) in enumerate(zip(plan.jobs, merged, strict=True), 1):
        results, single_s = row.results, float(np.mean(row.single_s))
        rows.append(table_row(job, results))
        timings.append(job_timing(job, results, single_s))
        if args.figures and job.motion_noise == 0:
            figures.append((job, results))
        print(
            f"[{k:>3}/{len(plan.jobs)}] {job.method:>13} n={job.episode_set.n_landmarks} noise={job.motion_noise:g}: "
            f"reward {rows[-1]['reward_mean']:6.2f} ± {rows[-1]['reward_std']:5.2f}  "
            f"sensed {rows[-1].get('sensed_reward_mean', float('nan')):6.2f}  MAE {rows[-1]['mae']:.3f}  "
            f"{timings[-1]['decision_ms']:8.3f} ms/decision  ({row.wall_s:.1f} s)",
            flush=True,
        )
    for job, results in figures:
        n = job.episode_set.n_landmarks
        save_trajectory_figure(
            out / f"trajectories_{job.method}_n{n}.png", results, job.episode_set.task(), f"{job.method}, {n} landmarks"
        )
    runtime = time.perf_counter() - started
    document = {
        "command": command,
        "episodes_file": str(args.episodes),
        "settings": {
            "icr": asdict(icr_config(args)),
            "icr_best": asdict(ICR_BEST),
            "cem": asdict(cem_config(args)),
            "planner_seed": args.planner_seed,
            "model_seeds": args.seeds,
            "timing_episodes": args.timing_episodes,
            "torch_threads": args.threads,
        },
        "skipped": plan.skipped,
        "results": rows,
    }
    timed_rows = [row | timing for row, timing in zip(rows, timings, strict=True)]
    table = (
        f"Reward mean ± std over the episodes, MAE (m); decision ms per landmark count. Runtime {runtime:.0f} s.\n\n"
        + wide_table(timed_rows)
        + "\n"
        + paper_comparison_table(
            timed_rows, method_key="method", extra_columns=[Column("decision ms", "decision_ms", ".3f")]
        )
    )
    atomic_write_json(out / "results.json", document)
    atomic_write_json(out / "timings.json", {"runtime_s": round(runtime, 1), "timings": timings})
    atomic_write_text(out / "table.md", table)
    return runtime


def main(argv: list[str] | None = None, backend: cli.Backend | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr for a bad flag or input (nothing written).

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).
        backend: Where the shards run (default: the installed backend, :func:`cli.installed_backend`;
            serially in this process without ``--workers`` / ``--address``).

    """
    return cli.handle_interrupts(lambda: _main(argv, backend))


def _main(argv: list[str] | None, backend: cli.Backend | None) -> int:
    given = sys.argv[1:] if argv is None else argv
    try:
        backend = cli.backend_or_installed(backend)
        command = shlex.join(["scripts/reproduce_table1.py", *cli.recorded_argv(given, backend)])
        args = cli.parse_args(build_parser(), argv, backend)
        cli.check_output(args.out)
        plan = plan_jobs(args)
    except ValueError as exc:
        return cli.fail(exc)
    for note in plan.skipped:
        print(f"skipped: {note}", file=sys.stderr)
    try:
        with cli.hold_output(args.out), cli.executor_of(backend, args) as executor:
            runtime = cli.write_staged(args.out, lambda stage: run(plan, args, stage, command, executor))
    except cli.RUN_ERRORS as exc:
        return cli.fail(exc)
    print(f"wrote {args.out / 'results.json'}, timings.json and table.md in {runtime:.0f} s")
    return 0
