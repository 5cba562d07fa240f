"""How iCR depends on its settings: a sweep on selection episodes, and the best-of-K choice.

iCR-landmark (docs/METHOD.md §5; :class:`policies.planners.ICRPlanner`) has four
settings (:class:`policies.planners.ICRConfig`): the range of its random initial
controls (``init_range``, a fraction of the control bound), the ascent's step size
(m² per nat), its iterations, and the number of random restarts K whose best plan by
the planning objective it keeps. This experiment runs iCR over

* a *one-factor-at-a-time* design: each factor over its values while the other three
  stay at the paper's setting (``ICRConfig()``: range 1, step 0.005, 100 iterations,
  1 restart), which is always run; and
* a small *joint grid* (the product of the ``--joint-*`` values; ``--no-joint`` skips it),

for every landmark count, without and (``--noise both``, the default) with motion
noise, on **selection episodes**: layouts drawn by
:func:`policies.episodes.generate_episode_sets` with ``--selection-seed`` (default
:data:`SELECTION_SEED`, never the test layouts' seed 2023, which is refused) and
estimate/sensor noise seeds ``SELECTION_NOISE_SEED + i`` for episode i (the test
episodes use ``EVAL_SEED + i``). The committed test episodes are never read.

The *best* setting is the one of largest *score* among those within the compute
budget (``--budget``: at most that many gradient steps per plan, restarts ×
iterations); the score is the mean over the landmark counts of the noise-free reward
mean divided by the paper setting's reward mean at that count (1 = the paper's
setting; ties go to the cheaper setting). It is what ``icr-best`` in Table I runs
(:data:`policies.planners.ICR_BEST`).

Writes, once everything ran, ``DIR/results.json`` (command, seeds, grid, budget, the
best setting and one row per setting, landmark count and noise: the config fields,
``gradient_steps``, ``reward_mean``, ``reward_std``, ``mae``, ``objective_mean`` (the
planned J on the estimates) and ``n_episodes``; seeded numbers only, so a rerun writes
the same bytes), ``DIR/timings.json`` (per row ``decision_ms`` for one robot on the
first ``--timing-episodes`` episodes, the plan's time spread over the horizon, and
``decision_ms_batched``), ``DIR/results.md`` (the tables) and ``DIR/sensitivity.png``
(reward against each factor, the others at the paper's setting).

Why one module: the sweep's grid, its shards, its timing and its tables and figure
read the same records; they are one experiment's parts, used nowhere else.

Examples:
    python scripts/icr_sweep.py --out outputs/icr_sweep
    python scripts/icr_sweep.py --out /tmp/s --landmarks 3 --episodes 4 --restarts 1 4 --no-joint --noise without

"""

from __future__ import annotations

import argparse
import itertools
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.episodes import EpisodeSet, generate_episode_sets
from policies.experiments import cli
from policies.experiments.table1 import DEFAULT_MOTION_NOISE
from policies.planners import ICRConfig, ICRPlanner
from policies.reporting import result_row
from policies.rollouts import EpisodeResult, run_batch
from sim.io import atomic_write_json, atomic_write_text, save_figure
from sim.markdown import Column, markdown_table

SELECTION_SEED = 41
"""Seed of the selection layouts (test layouts: 2023; PPO validation layouts: 7)."""

SELECTION_NOISE_SEED = 3_000_000
"""Base seed of the selection episodes' estimate and sensor noise (episode i uses this + i)."""

TEST_SEED = 2023
"""Seed of the committed test layouts (``scripts/make_episodes.py``), refused as a selection seed."""

PAPER = ICRConfig()
"""The paper's iCR setting, the centre of the one-factor-at-a-time design."""

FACTORS: tuple[str, ...] = ("init_range", "step_size", "iterations", "restarts")
"""The swept fields of :class:`ICRConfig`, in table order."""

FACTOR_LABELS = {
    "init_range": "initial control range (fraction of the bound)",
    "step_size": "step size (m² per nat)",
    "iterations": "iterations",
    "restarts": "restarts K",
}
"""Axis and table labels of the factors."""

DEFAULT_BUDGET = 6400
"""Default compute budget of the best setting: gradient steps per plan (restarts × iterations).

6400 steps (e.g. 64 restarts × 100 iterations) keep a decision below the CEM oracle's of
Table I (measured in one ``reproduce_table1.py`` run on the loaded 2-core machine: 5-11 ms
for one robot against the oracle's 26-50 ms); the seeded count stands in for the wall
time so that the choice is reproducible."""


@dataclass(frozen=True)
class SweepGrid:
    """The settings of a sweep.

    Attributes:
        init_range: One-factor values of the initial control range, fractions of the control bound in (0, 1].
        step_size: One-factor values of the step size, m² per nat (> 0).
        iterations: One-factor values of the gradient steps per plan (≥ 1).
        restarts: One-factor values of the random restarts K (≥ 1).
        joint_init_range: Joint-grid values of the initial control range.
        joint_step_size: Joint-grid values of the step size, m² per nat.
        joint_iterations: Joint-grid values of the iterations.
        joint_restarts: Joint-grid values of the restarts.
        joint: Run the joint grid (the product of the ``joint_*`` values, less the
            combinations over the compute budget).

    """

    init_range: tuple[float, ...] = (0.1, 0.25, 0.5, 1.0)
    step_size: tuple[float, ...] = (0.001, 0.0025, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)
    iterations: tuple[int, ...] = (25, 50, 100, 200, 400)
    restarts: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64)
    joint_init_range: tuple[float, ...] = (0.5, 1.0)
    joint_step_size: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2)
    joint_iterations: tuple[int, ...] = (100, 200)
    joint_restarts: tuple[int, ...] = (8, 32, 64)
    joint: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "joint":
                continue
            values = getattr(self, f.name)
            if not values:
                raise ValueError(f"sweep grid: {f.name} needs at least one value")
            factor = f.name.removeprefix("joint_")
            for v in values:  # ICRConfig's own checks name the field and its range
                try:
                    ICRConfig(**{factor: v})
                except ValueError as exc:
                    raise ValueError(f"sweep grid: {f.name}: {exc}") from None

    def settings(self, budget: int | None = None) -> list[ICRConfig]:
        """Every setting to run, without repeats: the paper's, one factor at a time, then the joint grid.

        Args:
            budget: Leave out joint-grid settings of more gradient steps per plan
                (restarts × iterations) than this (None: keep all); the
                one-factor settings always run, whatever they cost.

        """
        found = [PAPER]
        for factor in FACTORS:
            found += [replace(PAPER, **{factor: v}) for v in getattr(self, factor)]
        if self.joint:
            found += self.joint_settings(budget)
        return list(dict.fromkeys(found))

    def joint_settings(self, budget: int | None = None) -> list[ICRConfig]:
        """The joint grid: every combination of the ``joint_*`` values (within ``budget``, if given)."""
        values = [getattr(self, f"joint_{factor}") for factor in FACTORS]
        combos = [ICRConfig(**dict(zip(FACTORS, combo, strict=True))) for combo in itertools.product(*values)]
        return [c for c in combos if budget is None or c.gradient_steps <= budget]


@dataclass(frozen=True)
class SweepPlan:
    """Everything a sweep runs, validated.

    Attributes:
        settings: The iCR settings, in run order.
        sets: The selection episodes per landmark count.
        noises: Motion noise std of each row, metres per axis per step.
        grid: The grid the settings came from.
        budget: Most gradient steps per plan of the best setting (and of a joint-grid setting).

    """

    settings: list[ICRConfig]
    sets: dict[int, EpisodeSet]
    noises: tuple[float, ...]
    grid: SweepGrid
    budget: int


def selection_sets(counts: Sequence[int], n_episodes: int, seed: int = SELECTION_SEED) -> dict[int, EpisodeSet]:
    """The selection episodes: layouts drawn with ``seed`` (never the test seed), ``n_episodes`` per count.

    Raises:
        ValueError: If ``seed`` is the test layouts' seed.

    """
    if seed == TEST_SEED:
        raise ValueError(f"--selection-seed {seed} is the test episodes' seed; tune on separately drawn episodes")
    return generate_episode_sets(counts, n_episodes, seed)


def selection_seeds(n_episodes: int) -> list[int]:
    """Noise seeds of the selection episodes ``0 … n_episodes − 1``."""
    return [SELECTION_NOISE_SEED + i for i in range(n_episodes)]


def setting_fields(config: ICRConfig) -> dict[str, Any]:
    """The swept fields of a setting and its compute (gradient steps per plan), for a results row."""
    return {factor: getattr(config, factor) for factor in FACTORS} | {"gradient_steps": config.gradient_steps}


def evaluate_setting(
    config: ICRConfig, episode_set: EpisodeSet, motion_noise: float, planner_seed: int, timing_episodes: int
) -> tuple[list[EpisodeResult], float, list[float]]:
    """Run iCR with ``config`` on a configuration's selection episodes (batched, one seeded planner).

    Returns:
        ``(results, mean planned objective J in nats, wall time per single-robot decision of each timing run)``.

    """
    task = episode_set.task(motion_noise=motion_noise)
    episodes, seeds = episode_set.episodes, selection_seeds(len(episode_set.episodes))
    planner = ICRPlanner(task, config, seed=planner_seed)
    results = run_batch(planner, task, episodes, seeds)
    objective = float(np.mean(planner.last_objective))
    single = [
        run_batch(ICRPlanner(task, config, seed=planner_seed), task, [episodes[i]], [seeds[i]])[0].decision_s
        for i in range(min(timing_episodes, len(episodes)))
    ]
    return results, objective, single


def score(rows: Sequence[dict[str, Any]], config: ICRConfig) -> float | None:
    """Mean over landmark counts of a setting's noise-free reward mean relative to the paper setting's.

    Returns:
        The score, or None if the setting or the paper's lacks a noise-free row at some count.

    """
    key = setting_fields(config)
    paper = setting_fields(PAPER)
    clean = [r for r in rows if r["motion_noise"] == 0]
    counts = sorted({r["landmarks"] for r in clean})
    ratios = []
    for n in counts:
        mine = [r for r in clean if r["landmarks"] == n and {k: r[k] for k in key} == key]
        base = [r for r in clean if r["landmarks"] == n and {k: r[k] for k in paper} == paper]
        if not mine or not base:
            return None
        ratios.append(mine[0]["reward_mean"] / base[0]["reward_mean"])
    return round(float(np.mean(ratios)), 4) if ratios else None


def select_best(rows: Sequence[dict[str, Any]], settings: Sequence[ICRConfig], budget: int) -> dict[str, Any]:
    """The setting of largest :func:`score` within ``budget`` gradient steps per plan (ties: the cheaper).

    Raises:
        ValueError: If no setting fits the budget.

    """
    eligible = [(s, score(rows, s)) for s in settings if s.gradient_steps <= budget]
    eligible = [(s, v) for s, v in eligible if v is not None]
    if not eligible:
        raise ValueError(f"no setting within --budget {budget} gradient steps per plan")
    best, value = max(eligible, key=lambda sv: (sv[1], -sv[0].gradient_steps))
    return {"config": asdict(best), "score": value, "gradient_steps": best.gradient_steps, "budget": budget}


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    d = SweepGrid()
    p = cli.Parser(prog="icr_sweep.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="output folder (replaced as a whole)")
    p.add_argument("--landmarks", type=cli.positive_int, nargs="+", default=[3, 5, 8], help="landmark counts")
    p.add_argument("--episodes", type=cli.positive_int, default=50, help="selection episodes per landmark count")
    p.add_argument(
        "--selection-seed",
        type=cli.non_negative_int,
        default=SELECTION_SEED,
        help=f"seed of the selection layouts (default {SELECTION_SEED}; the test seed {TEST_SEED} is refused)",
    )
    p.add_argument("--noise", choices=["both", "without"], default="both", help="also run the w/ noise rows")
    p.add_argument("--motion-noise", type=cli.positive_float, default=DEFAULT_MOTION_NOISE, help="w/ noise std, m")
    p.add_argument("--planner-seed", type=cli.non_negative_int, default=0, help="seed of the initial controls")
    for name, kind, what in (
        ("init-range", cli.unit_fraction, "initial control range, fraction of the bound in (0, 1]"),
        ("step-size", cli.positive_float, "step size, m² per nat, > 0"),
        ("iterations", cli.positive_int, "gradient steps per plan, ≥ 1"),
        ("restarts", cli.positive_int, "random restarts K, ≥ 1"),
    ):
        field = name.replace("-", "_")
        p.add_argument(
            f"--{name}", type=kind, nargs="+", default=list(getattr(d, field)), help=f"one-factor values: {what}"
        )
        p.add_argument(
            f"--joint-{name}",
            type=kind,
            nargs="+",
            default=list(getattr(d, f"joint_{field}")),
            help=f"joint-grid values: {what}",
        )
    p.add_argument("--no-joint", action="store_true", help="run only the one-factor-at-a-time design")
    p.add_argument(
        "--budget",
        type=cli.positive_int,
        default=DEFAULT_BUDGET,
        help=f"most gradient steps per plan (restarts × iterations) of the best setting (default {DEFAULT_BUDGET})",
    )
    p.add_argument("--timing-episodes", type=cli.positive_int, default=2, help="episodes timed with a batch of one")
    p.add_argument("--threads", type=cli.positive_int, default=1, help="torch threads")
    return p


def grid_of(args: argparse.Namespace) -> SweepGrid:
    """The :class:`SweepGrid` of the command line."""
    values = {}
    for factor in FACTORS:
        values[factor] = tuple(getattr(args, factor))
        values[f"joint_{factor}"] = tuple(getattr(args, f"joint_{factor}"))
    return SweepGrid(**values, joint=not args.no_joint)


def plan_sweep(args: argparse.Namespace) -> SweepPlan:
    """Check the flags and draw the selection episodes before anything runs.

    Raises:
        ValueError: For a bad grid, the test seed as selection seed, or a budget no setting fits.

    """
    grid = grid_of(args)
    settings = grid.settings(args.budget)
    if not any(s.gradient_steps <= args.budget for s in settings):
        raise ValueError(f"no setting of the grid fits --budget {args.budget} gradient steps per plan")
    sets = selection_sets(list(dict.fromkeys(args.landmarks)), args.episodes, args.selection_seed)
    noises = (0.0, args.motion_noise) if args.noise == "both" else (0.0,)
    return SweepPlan(settings, sets, noises, grid, args.budget)


def _cell(row: dict[str, Any] | None) -> str | None:
    return f"{row['reward_mean']:.2f} ± {row['reward_std']:.2f}, {row['mae']:.2f}" if row else None


def settings_table(settings: Sequence[ICRConfig], rows: Sequence[dict[str, Any]], counts: Sequence[int]) -> str:
    """A markdown table: a line per setting and noise, reward/MAE per landmark count, score and decision ms."""
    lines = []
    for s in settings:
        key = setting_fields(s)
        mine = [r for r in rows if {k: r[k] for k in key} == key]
        for noise in sorted({r["motion_noise"] for r in mine}):
            by_n = {r["landmarks"]: r for r in mine if r["motion_noise"] == noise}
            lines.append({"setting": s, "noise": noise, "by_n": by_n, "score": score(rows, s) if noise == 0 else None})

    def per_count(key: str, spec: str) -> Column:
        header = {"decision_ms": "decision ms per count", "objective_mean": "planned J per count"}[key]

        def text(line: dict[str, Any]) -> str:
            return " / ".join(format(line["by_n"][n][key], spec) if n in line["by_n"] else "—" for n in counts)

        return Column(header, text)

    def count(n: int) -> Column:
        return Column(f"{n} landmarks: reward, MAE", lambda line: _cell(line["by_n"].get(n)))

    columns = [
        Column("init range", lambda line: f"{line['setting'].init_range:g}"),
        Column("step", lambda line: f"{line['setting'].step_size:g}"),
        Column("iterations", lambda line: line["setting"].iterations),
        Column("restarts", lambda line: line["setting"].restarts),
        Column("grad. steps", lambda line: line["setting"].gradient_steps),
        Column("noise", lambda line: "w/" if line["noise"] else "w/o"),
        *map(count, counts),
        per_count("objective_mean", ".1f"),
        Column("score", lambda line: "" if line["score"] is None else f"{line['score']:.3f}"),
        per_count("decision_ms", ".3g"),
    ]
    return markdown_table(columns, lines)


def one_factor_settings(grid: SweepGrid, factor: str) -> list[ICRConfig]:
    """The settings of the one-factor design of ``factor`` (the paper's included), by value."""
    values = sorted({*getattr(grid, factor), getattr(PAPER, factor)})
    return [replace(PAPER, **{factor: v}) for v in values]


def report(plan: SweepPlan, rows: list[dict[str, Any]], best: dict[str, Any], command: str, runtime: float) -> str:
    """The ``results.md`` text: the one-factor tables, the joint grid and the chosen setting."""
    counts = sorted(plan.sets)
    n_episodes = len(next(iter(plan.sets.values())).episodes)
    parts = [
        "# iCR sensitivity (selection episodes)\n\n",
        f"`{command}`: {len(plan.settings)} settings × {len(counts)} landmark counts × {len(plan.noises)} noise "
        f"settings on {n_episodes} selection episodes per count (layout seed in results.json, noise seeds "
        f"{SELECTION_NOISE_SEED} + i). Reward mean ± std, MAE (m); planned J = the planning objective of the plan "
        f"on the initial estimates (nats); score = mean over counts of the w/o-noise reward relative to the paper's "
        f"setting; decision ms = one robot, plan time / horizon. Runtime {runtime:.0f} s.\n",
    ]
    for factor in FACTORS:
        parts.append(f"\n## {FACTOR_LABELS[factor]}, the others at the paper's setting\n\n")
        parts.append(settings_table(one_factor_settings(plan.grid, factor), rows, counts))
    if plan.grid.joint:
        joint = plan.grid.joint_settings(plan.budget)
        parts.append(
            f"\n## Joint grid (settings within {plan.budget} gradient steps per plan)\n\n"
            + settings_table(joint, rows, counts)
        )
    cfg = best["config"]
    parts.append(
        f"\n## Best within {best['budget']} gradient steps per plan\n\n"
        f"init_range {cfg['init_range']:g}, step_size {cfg['step_size']:g}, iterations {cfg['iterations']}, "
        f"restarts {cfg['restarts']} ({best['gradient_steps']} gradient steps per plan): score {best['score']:.3f}.\n"
    )
    return "".join(parts)


def sensitivity_figure(path: Path, plan: SweepPlan, rows: list[dict[str, Any]]) -> None:
    """Reward mean (± standard error) against each factor, the others at the paper's setting, per landmark count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = sorted(plan.sets)
    fig, axes = plt.subplots(1, len(FACTORS), figsize=(4.2 * len(FACTORS), 3.6), squeeze=False)
    for ax, factor in zip(axes[0], FACTORS, strict=True):
        settings = one_factor_settings(plan.grid, factor)
        for j, n in enumerate(counts):
            for noise in plan.noises:
                found = []
                for s in settings:
                    key = setting_fields(s)
                    match = [
                        r
                        for r in rows
                        if r["landmarks"] == n and r["motion_noise"] == noise and {k: r[k] for k in key} == key
                    ]
                    if match:
                        found.append((getattr(s, factor), match[0]))
                if not found:
                    continue
                x = [v for v, _ in found]
                y = np.array([r["reward_mean"] for _, r in found])
                err = np.array([r["reward_std"] / np.sqrt(r["n_episodes"]) for _, r in found])
                style = "-" if noise == 0 else "--"
                label = f"{n} landmarks" + ("" if noise == 0 else " w/ noise")
                ax.errorbar(x, y, yerr=err, fmt="o" + style, color=f"C{j}", ms=3, capsize=2, label=label)
        ax.axvline(getattr(PAPER, factor), color="0.6", lw=0.8, ls=":")
        ax.set_xscale("log")
        ticks = [getattr(s, factor) for s in settings]
        ax.set_xticks(ticks, [f"{v:g}" for v in ticks], fontsize=7)
        ax.minorticks_off()
        ax.set_xlabel(FACTOR_LABELS[factor])
        ax.set_ylabel("reward (selection episodes)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("iCR sensitivity: one factor at a time around the paper's setting (dotted)")
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def run(plan: SweepPlan, args: argparse.Namespace, out: Path, command: str) -> float:
    """Run every setting, landmark count and noise setting; write results, timings, table and figure into ``out``.

    Returns:
        The runtime, seconds.

    """
    started = time.perf_counter()
    torch.set_num_threads(args.threads)
    rows, timings = [], []
    total = len(plan.settings) * len(plan.sets) * len(plan.noises)
    k = 0
    for config in plan.settings:
        for n, episode_set in plan.sets.items():
            for noise in plan.noises:
                k += 1
                t0 = time.perf_counter()
                results, objective, single = evaluate_setting(
                    config, episode_set, noise, args.planner_seed, args.timing_episodes
                )
                base = result_row("icr", n, noise, results)
                row = setting_fields(config) | {
                    "landmarks": n,
                    "motion_noise": noise,
                    "reward_mean": base["reward_mean"],
                    "reward_std": base["reward_std"],
                    "mae": base["mae"],
                    "objective_mean": round(objective, 4),
                    "n_episodes": len(results),
                }
                rows.append(row)
                timing = setting_fields(config) | {
                    "landmarks": n,
                    "motion_noise": noise,
                    "decision_ms": round(1e3 * float(np.mean(single)), 4) if single else None,
                    "decision_ms_batched": round(1e3 * float(np.mean([r.decision_s for r in results])), 4),
                }
                timings.append(timing)
                print(
                    f"[{k:>4}/{total}] range {config.init_range:<5g} step {config.step_size:<7g} "
                    f"it {config.iterations:<4} K {config.restarts:<3} n={n} noise={noise:g}: "
                    f"reward {row['reward_mean']:6.2f} ± {row['reward_std']:5.2f}  J {objective:6.2f}  "
                    f"MAE {row['mae']:.3f}  {timing['decision_ms']:8.3f} ms/decision  "
                    f"({time.perf_counter() - t0:.1f} s)",
                    flush=True,
                )
    best = select_best(rows, plan.settings, args.budget)
    runtime = time.perf_counter() - started
    document = {
        "command": command,
        "selection_seed": args.selection_seed,
        "selection_noise_seed": SELECTION_NOISE_SEED,
        "episodes_per_count": args.episodes,
        "landmarks": sorted(plan.sets),
        "motion_noise": list(plan.noises),
        "planner_seed": args.planner_seed,
        "torch_threads": args.threads,
        "paper_setting": asdict(PAPER),
        "grid": asdict(plan.grid),
        "best": best,
        "results": rows,
    }
    timed = [r | {"decision_ms": t["decision_ms"]} for r, t in zip(rows, timings, strict=True)]
    atomic_write_json(out / "results.json", document)
    atomic_write_json(out / "timings.json", {"runtime_s": round(runtime, 1), "timings": timings})
    atomic_write_text(out / "results.md", report(plan, timed, best, command, runtime))
    sensitivity_figure(out / "sensitivity.png", plan, rows)
    return runtime


def main(argv: list[str] | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr for a bad flag (nothing written).

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).

    """
    given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["scripts/icr_sweep.py", *map(str, given)])
    code, args, runtime = cli.run_command(
        build_parser(), argv, None, plan_sweep, lambda plan, args, stage, _: run(plan, args, stage, command)
    )
    if code == 0:
        print(f"wrote {args.out / 'results.json'}, timings.json, results.md and sensitivity.png in {runtime:.0f} s")
    return code
