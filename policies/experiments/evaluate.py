"""The evaluation command: trained policies on fixed test episodes with the protocol of docs/METHOD.md §6.

For every configuration of the episode file and every model, the three seed models
(0, 10, 100) run 10 episodes each (seed index i runs episodes 10i … 10i+9) with
deterministic actions and seeded noise. Writes ``DIR/results.json`` (seeded numbers
only, so a rerun is byte-identical), ``DIR/timings.json`` (wall time per decision),
``DIR/table.md`` (beside the paper's Table I) and ``DIR/trajectories_<model>_n<N>.png``.

The work splits into one :class:`Shard` per (model, configuration, seed model): the
protocol's unit, a batch of that seed model's episodes. :func:`plan_shards`,
:func:`run_shard` and :func:`merge` are the whole run; the serial run maps
:func:`run_shard` in this process, ``scripts/evaluate.py --workers N`` over Ray workers,
and both write the same bytes to ``results.json``.

Examples:
    python scripts/evaluate.py --episodes policies/pretrained/episodes.json --models ppo-att ppo-mlp --out outputs/eval
    python scripts/evaluate.py --train-landmarks 5 --models ppo-att --out outputs/att5-everywhere

"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from policies.checkpoints import (
    SEEDS,
    checkpoint_path,
    family_paths,
    load_family,
    load_policy,
    trained_counts,
    trained_sensor,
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
from policies.reporting import (
    SENSED_COLUMN,
    decision_ms,
    paper_comparison_table,
    result_row,
    save_trajectory_figure,
    timing_row,
)
from policies.rollouts import EpisodeResult, inference_threads, model_actor, run_batch
from sim.config import FOV_SHAPES, TaskConfig
from sim.io import atomic_write_json, atomic_write_text
from sim.landmark_env import observation_space


@dataclass(frozen=True)
class EvaluationJob:
    """One model on one configuration, its seed models checked loadable.

    Attributes:
        model: Model folder name.
        episode_set: The configuration's episodes.
        task: The task it runs (the trained FoV unless overridden, the motion noise asked for).
        checkpoints: The seed models' ``model.zip`` paths, in seed order.

    """

    model: str
    episode_set: EpisodeSet
    task: TaskConfig
    checkpoints: tuple[Path, ...]


@dataclass(frozen=True)
class Shard:
    """One seed model's share of one job: the unit of work a worker runs (picklable, self-contained).

    Attributes:
        job: Index of its :class:`EvaluationJob` in the plan.
        checkpoint: The seed model's ``model.zip``.
        task: The job's task.
        indices: The episodes it runs (indices into the configuration's episodes).
        episodes: Those episodes' layouts, in order.

    """

    job: int
    checkpoint: Path
    task: TaskConfig
    indices: range
    episodes: tuple[dict[str, Any], ...]


def train_label(text: str) -> str:
    """``--train-landmarks``: a count like 5 or counts like 3-5-8."""
    if not all(part.isdigit() and int(part) > 0 for part in text.split("-")):
        raise argparse.ArgumentTypeError(f"must be a count like 5 or counts like 3-5-8, got {text}")
    return text


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    p = cli.Parser(prog="evaluate.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="episode file (docs/METHOD.md §6 schema)")
    p.add_argument("--models", nargs="+", default=["ppo-att", "ppo-mlp"], help="model folders under --checkpoints")
    p.add_argument("--out", type=Path, default=Path("outputs/eval"), help="output folder (replaced as a whole)")
    p.add_argument("--checkpoints", type=Path, default=PRETRAINED_DIR, help="root of <model>/n<N>/seed<S>/model.zip")
    p.add_argument(
        "--train-landmarks",
        type=train_label,
        default=None,
        help="run the checkpoints of folder n<N> (e.g. 5, or 3-4-5-6-7-8 for the mixed-count model) on every "
        "configuration (attention models serve any N)",
    )
    p.add_argument("--motion-noise", type=cli.non_negative_float, default=0.0, help="motion noise std, m (>= 0)")
    p.add_argument("--landmarks", type=cli.positive_int, nargs="+", default=None, help="only these configurations")
    p.add_argument("--seeds", type=cli.non_negative_int, nargs="+", default=list(SEEDS), help="seed models")
    p.add_argument("--fov-shape", choices=FOV_SHAPES, default=None, help="default: as trained (manifest)")
    p.add_argument("--fov-size", type=cli.positive_float, default=None, help="> 0; default: as trained (manifest)")
    return p


def plan(args: argparse.Namespace) -> list[EvaluationJob]:
    """Read the episode file and load every checkpoint and manifest, before anything runs.

    Raises:
        ValueError: Naming the first missing or broken input.

    """
    sets = select_configurations(load_episode_file(args.episodes), args.landmarks, args.episodes)
    jobs = []
    for model in args.models:
        for n, episode_set in sets.items():
            folder = args.train_landmarks or n
            first = checkpoint_path(model, folder, args.seeds[0], args.checkpoints)
            sensor = trained_sensor(first) if first.is_file() else {}
            if args.fov_shape is not None:
                sensor["fov_shape"] = args.fov_shape
            if args.fov_size is not None:
                sensor["fov_size"] = args.fov_size
            task = episode_set.task(motion_noise=args.motion_noise, **sensor)
            check_episodes(episode_set, task)
            load_family(args.checkpoints, model, folder, args.seeds, observation_space(task))
            paths = tuple(family_paths(args.checkpoints, model, folder, args.seeds))
            jobs.append(EvaluationJob(model, episode_set, task, paths))
    return jobs


def plan_shards(jobs: Sequence[EvaluationJob]) -> list[Shard]:
    """Split the jobs by seed model (docs/METHOD.md §6: seed model k runs the k-th share), in run order."""
    shards = []
    for j, job in enumerate(jobs):
        episodes = job.episode_set.episodes
        for path, chunk in zip(job.checkpoints, protocol_chunks(len(episodes), len(job.checkpoints)), strict=True):
            if len(chunk):
                shards.append(Shard(j, path, job.task, chunk, tuple(episodes[i] for i in chunk)))
    return shards


def run_shard(shard: Shard) -> list[EpisodeResult]:
    """Run one shard: its seed model on its episodes, batched (what :func:`~policies.rollouts.evaluate_actors` does)."""
    policy = load_policy(shard.checkpoint, observation_space(shard.task))
    with inference_threads():
        return run_batch(model_actor(policy), shard.task, list(shard.episodes), episode_seeds(shard.indices))


def merge(jobs: Sequence[EvaluationJob], shards: Sequence[Shard], partials: Sequence[list[EpisodeResult]]) -> list:
    """Each job's results in episode order, from the shards' results (in any shard order)."""
    results: list[list[tuple[int, EpisodeResult]]] = [[] for _ in jobs]
    for shard, partial in zip(shards, partials, strict=True):
        results[shard.job].extend(zip(shard.indices, partial, strict=True))
    return [[r for _, r in sorted(pairs, key=lambda pair: pair[0])] for pairs in results]


def run(
    jobs: list[EvaluationJob], args: argparse.Namespace, out: Path, executor: cli.Executor = cli.serial_map
) -> None:
    """Run every job's shards with ``executor`` and write results, timings, table and figures into ``out``."""
    shards = plan_shards(jobs)
    merged = merge(jobs, shards, executor(run_shard, shards))
    rows, timings = [], []
    for job, results in zip(jobs, merged, strict=True):
        n = job.episode_set.n_landmarks
        row = result_row(job.model, n, args.motion_noise, results)
        mixed = trained_counts(job.checkpoints[0])
        label = args.train_landmarks or ("-".join(map(str, mixed)) if mixed else None)
        if label:
            row["train_landmarks"] = int(label) if label.isdigit() else label
        rows.append(row)
        timings.append(timing_row(job.model, n, args.motion_noise, decision_ms=decision_ms(results)))
        save_trajectory_figure(
            out / f"trajectories_{job.model}_n{n}.png",
            results,
            job.task,
            f"{job.model}, {n} landmarks (trained on {label or n})",
        )
        print(
            f"{job.model:>10} n={n}: reward {row['reward_mean']:.2f} ± {row['reward_std']:.2f}, "
            f"sensed {row.get('sensed_reward_mean', float('nan')):.2f}, MAE {row['mae']:.3f}"
        )
    atomic_write_json(out / "results.json", {"results": rows})
    atomic_write_json(out / "timings.json", {"timings": timings})
    atomic_write_text(out / "table.md", paper_comparison_table(rows, extra_columns=(SENSED_COLUMN,)))


def main(argv: list[str] | None = None, backend: cli.Backend | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr for a bad flag or input (nothing written).

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).
        backend: Where the shards run (default: the installed backend, :func:`cli.installed_backend`;
            serially in this process without ``--workers`` / ``--address``).

    """
    try:
        backend = cli.backend_or_installed(backend)
    except cli.BackendError as exc:
        return cli.fail(exc)
    code, args, _ = cli.run_command(build_parser(), argv, backend, plan, run)
    if code == 0:
        print(f"wrote {args.out / 'results.json'}, timings.json, table.md and trajectory figures")
    return code
