"""Non-uniform initial information (paper Fig. 4): is the well-known landmark left for last.

One landmark of every test layout starts with high information (default 25 per
axis), the others with the base value (default 0.5). By default it is landmark
0, a uniformly random one of the layout (layouts are drawn i.i.d.);
``--high-landmark nearest`` picks the one nearest the agent's start instead, the
one a policy would otherwise visit first, which is harder (it is often seen from
the first position whatever the policy does). The same
layouts and noise seeds are also run with uniform base information. Per episode
and method this reports:

* the high-information landmark's *share of the sensing*: its part of the
  information gained over the episode, Σ ΔY of that landmark / Σ ΔY of all,
  i.e. where the soft FoV spent its measurements (the log-det share is reported
  too, but it is small for a high-information landmark whatever the policy does,
  so it is no evidence of prioritization);
* whether it was measured last (every other measured landmark first measured
  strictly earlier) or never;
* whether its non-uniform share is *clearly less* than its uniform share
  (below ``--clear-ratio`` times it), and the fraction of episodes where it is,
  against ``--target`` (default 80 % of the episodes).

Writes ``DIR/prioritization.json`` (seeded numbers only), ``DIR/timings.json``,
``DIR/prioritization.md`` and ``DIR/prioritization_<method>.png`` (Fig. 4-style
trajectories, high-information landmark in green, uniform case below).

Examples:
    python scripts/prioritization.py --out outputs/prioritization
    python scripts/prioritization.py --out /tmp/prio --methods ppo-att icr greedy --landmarks 8

"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.checkpoints import LEARNED_METHODS, SEEDS, load_family
from policies.episodes import (
    EPISODES_FILE,
    PRETRAINED_DIR,
    EpisodeSet,
    episode_seeds,
    load_episode_file,
    protocol_owner,
    select_configurations,
)
from policies.experiments import cli
from policies.planners import PLANNERS, make_planner
from policies.rollouts import EpisodeResult, model_actor, run_batch
from sim.config import TaskConfig
from sim.fov import in_fov
from sim.io import atomic_write_json, atomic_write_text, save_figure
from sim.landmark_env import observation_space
from sim.markdown import Column, markdown_table

LEARNED = LEARNED_METHODS


@dataclass(frozen=True)
class PrioritizationConfig:
    """The experiment's settings (paper Fig. 4, docs/METHOD.md §1).

    Attributes:
        high_info: Initial information of the high-information landmark per axis, 1/m².
        base_info: Initial information of the others (and of all in the uniform case), 1/m².
        clear_ratio: "Clearly less" means a share below this fraction of the uniform share.
        target: Fraction of episodes that should show it.

    """

    high_info: float = 25.0
    base_info: float = 0.5
    clear_ratio: float = 0.5
    target: float = 0.8

    def __post_init__(self) -> None:
        for name in ("high_info", "base_info"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"--{name.replace('_', '-')} must be a finite number > 0, got {value}")
        for name in ("clear_ratio", "target"):
            value = getattr(self, name)
            if not 0 < value <= 1:
                raise ValueError(f"--{name.replace('_', '-')} must be in (0, 1], got {value}")


def high_landmark(episode: dict[str, Any], rule: str) -> int:
    """Index of the high-information landmark: ``"nearest"`` to the start, or a fixed index.

    Raises:
        ValueError: For a rule that is neither ``"nearest"`` nor a valid index.

    """
    landmarks = np.asarray(episode["landmarks"], dtype=float)
    if rule == "nearest":
        return int(np.linalg.norm(landmarks - np.asarray(episode["agent"]), axis=1).argmin())
    if not rule.lstrip("-").isdigit():
        raise ValueError(f"--high-landmark must be 'nearest' or a landmark index, got {rule!r}")
    index = int(rule)
    if not 0 <= index < len(landmarks):
        raise ValueError(f"--high-landmark {rule} is not a landmark index (0 … {len(landmarks) - 1})")
    return index


def episode_metrics(result: EpisodeResult, initial: np.ndarray, high: int, task: TaskConfig) -> dict[str, Any]:
    """Sensing share, log-det share and visit order of landmark ``high`` in one episode.

    Args:
        result: The episode's outcome.
        initial: Initial information diagonals (n, 2).
        high: Index of the landmark of interest.
        task: The task (its sensor decides what was measured).

    """
    gained = (result.information - initial).sum(axis=1)
    logdet = np.log(result.information / initial).sum(axis=1)
    # Measurements happen at x_1 … x_T, inside the hard FoV of the true landmark.
    measured = in_fov(result.trajectory[1:], result.landmarks[None], task.sensor)  # (T, n)
    first = np.where(measured.any(axis=0), measured.argmax(axis=0), -1)
    others = [first[j] for j in range(len(first)) if j != high and first[j] >= 0]
    never = bool(first[high] < 0)
    last = bool(not never and others and all(f < first[high] for f in others))
    return {
        "sensing_share": float(gained[high] / gained.sum()) if gained.sum() > 0 else 0.0,
        "logdet_share": float(logdet[high] / logdet.sum()) if logdet.sum() > 0 else 0.0,
        "first_measured": int(first[high]),
        "never": never,
        "last": last,
        "reward": round(result.reward, 6),
    }


def build_actors(method: str, episode_set: EpisodeSet, task: TaskConfig, models: list, seed: int) -> list:
    """One actor per episode: a learned method's protocol seed model, or a fresh planner."""
    if method in LEARNED:
        return [model_actor(models[k]) for k in protocol_owner(len(episode_set.episodes), len(models))]
    return [make_planner(method, task, [ep], seed=seed) for ep in episode_set.episodes]


def compare(records: list[dict], config: PrioritizationConfig) -> list[dict]:
    """Mark each episode record ``less`` / ``clearly_less``: its non-uniform share against its uniform one."""
    for r in records:
        share, uniform = r["non_uniform"]["sensing_share"], r["uniform"]["sensing_share"]
        r["less"] = share < uniform
        r["clearly_less"] = share < config.clear_ratio * uniform
    return records


def run_method(
    method: str, episode_set: EpisodeSet, models: list, highs: list[int], config: PrioritizationConfig, seed: int
) -> tuple[list[dict], list[tuple[EpisodeResult, EpisodeResult]]]:
    """Run every episode non-uniform and uniform; return per-episode records and the raw results."""
    task = episode_set.task()
    n = episode_set.n_landmarks
    records, raw = [], []
    for setting in ("non-uniform", "uniform"):
        actors = build_actors(method, episode_set, task, models, seed)
        for i, (episode, high) in enumerate(zip(episode_set.episodes, highs, strict=True)):
            initial = np.full((n, 2), config.base_info)
            if setting == "non-uniform":
                initial[high] = config.high_info
            result = run_batch(actors[i], task, [episode], episode_seeds([i]), info=initial)[0]
            metrics = episode_metrics(result, initial, high, task)
            if setting == "non-uniform":
                records.append({"episode": i, "high_landmark": high, "non_uniform": metrics})
                raw.append([result])
            else:
                records[i]["uniform"] = metrics
                raw[i].append(result)
    return compare(records, config), [tuple(pair) for pair in raw]


def summarize(method: str, records: list[dict], config: PrioritizationConfig) -> dict[str, Any]:
    """Shares, visit order and the fraction of episodes meeting the criterion."""

    def mean(setting: str, key: str) -> float:
        return round(float(np.mean([r[setting][key] for r in records])), 4)

    def rate(setting: str, test: Any) -> float:
        return round(float(np.mean([test(r[setting]) for r in records])), 4)

    clearly = float(np.mean([r["clearly_less"] for r in records]))
    summary = {
        "method": method,
        "episodes": len(records),
        "clearly_less_fraction": round(clearly, 4),
        "less_fraction": round(float(np.mean([r["less"] for r in records])), 4),
    }
    for setting, key in (("non_uniform", "non_uniform"), ("uniform", "uniform")):
        summary[key] = {
            "sensing_share": mean(setting, "sensing_share"),
            "logdet_share": mean(setting, "logdet_share"),
            "last_fraction": rate(setting, lambda m: m["last"]),
            "never_fraction": rate(setting, lambda m: m["never"]),
            "last_or_never_fraction": rate(setting, lambda m: m["last"] or m["never"]),
            "reward_mean": mean(setting, "reward"),
        }
    summary["meets_target"] = clearly >= config.target
    return summary


def markdown(summaries: list[dict], config: PrioritizationConfig, n: int) -> str:
    """The summary table."""

    def both(key: str, spec: str, header: str) -> list[Column]:
        return [
            Column(f"{header}non-uniform", lambda s: s["non_uniform"][key], spec),
            Column("uniform", lambda s: s["uniform"][key], spec),
        ]

    def clearly(s: dict) -> str:
        return f"{s['clearly_less_fraction']:.0%} {'✓' if s['meets_target'] else '✗'}"

    columns = [
        Column("method", "method"),
        *both("sensing_share", ".3f", "sensing share: "),
        Column("clearly less (episodes)", clearly),
        Column("less", "less_fraction", ".0%"),
        *both("last_or_never_fraction", ".0%", "last or never: "),
        *both("never_fraction", ".0%", "never: "),
        *both("logdet_share", ".3f", "log-det share: "),
    ]
    caption = (
        f"High-information landmark (initial information {config.high_info:g} vs {config.base_info:g}), "
        f"{n} landmarks, {summaries[0]['episodes']} episodes. 'Clearly less': non-uniform sensing share "
        f"< {config.clear_ratio:g} × uniform share; target {config.target:.0%} of episodes.\n\n"
    )
    return caption + markdown_table(columns, summaries)


def save_pairs_figure(path: Path, pairs: list, highs: list[int], task: TaskConfig, title: str, columns: int) -> None:
    """Fig. 4-style panels: non-uniform runs on top, the same layouts with uniform information below."""
    import matplotlib.pyplot as plt

    from sim.render2d import draw_scene

    shown = list(range(min(columns, len(pairs))))
    fig, axes = plt.subplots(2, len(shown), figsize=(3.6 * len(shown), 7.4), squeeze=False)
    for col, i in enumerate(shown):
        for row, (result, label) in enumerate(zip(pairs[i], ("non-uniform", "uniform"), strict=True)):
            ax = axes[row][col]
            draw_scene(ax, result.landmarks, result.mean, result.information, result.trajectory, task.sensor,
                       task.bound, title=f"episode {i}, {label}: reward {result.reward:.1f}")  # fmt: skip
            if row == 0:
                ax.scatter(*result.landmarks[highs[i]], s=140, c="limegreen", edgecolors="k", zorder=5,
                           label="high information")  # fmt: skip
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    defaults = PrioritizationConfig()
    p = cli.Parser(prog="prioritization.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=Path, default=EPISODES_FILE, help="episode file (docs/METHOD.md §6 schema)")
    p.add_argument("--out", type=Path, required=True, help="output folder (replaced as a whole)")
    p.add_argument("--landmarks", type=cli.positive_int, default=5, help="configuration to run (default 5)")
    p.add_argument("--methods", nargs="+", choices=LEARNED + PLANNERS, default=["ppo-att"])
    p.add_argument("--checkpoints", type=Path, default=PRETRAINED_DIR, help="root of <model>/n<N>/seed<S>/model.zip")
    p.add_argument("--seeds", type=cli.non_negative_int, nargs="+", default=list(SEEDS), help="seed models")
    p.add_argument("--high-info", type=cli.positive_float, default=defaults.high_info, help="> 0, 1/m²")
    p.add_argument("--base-info", type=cli.positive_float, default=defaults.base_info, help="> 0, 1/m²")
    p.add_argument("--high-landmark", default="0", help="a landmark index (default 0) or 'nearest' to the start")
    p.add_argument("--clear-ratio", type=cli.unit_fraction, default=defaults.clear_ratio, help="in (0, 1]")
    p.add_argument("--target", type=cli.unit_fraction, default=defaults.target, help="in (0, 1]")
    p.add_argument("--episodes-limit", type=cli.positive_int, default=None, help="only the first K episodes")
    p.add_argument("--planner-seed", type=cli.non_negative_int, default=0)
    p.add_argument("--figure-episodes", type=cli.non_negative_int, default=3, help="panels in the figure (0: none)")
    return p


@dataclass
class Plan:
    """A validated run: settings, the configuration's episodes, the high landmarks and loaded models."""

    config: PrioritizationConfig
    episode_set: EpisodeSet
    highs: list[int]
    models: dict[str, list]


def plan(args: argparse.Namespace) -> Plan:
    """Validate the settings, read the episodes and load every checkpoint before anything runs.

    Raises:
        ValueError: Naming the first bad setting or missing or broken input.

    """
    config = PrioritizationConfig(args.high_info, args.base_info, args.clear_ratio, args.target)
    sets = select_configurations(load_episode_file(args.episodes), [args.landmarks], args.episodes)
    es = sets[args.landmarks].limited(args.episodes_limit)
    highs = [high_landmark(ep, args.high_landmark) for ep in es.episodes]
    space = observation_space(es.task())
    models = {
        m: load_family(args.checkpoints, m, es.n_landmarks, args.seeds, space)
        for m in dict.fromkeys(args.methods)
        if m in LEARNED
    }
    return Plan(config, es, highs, models)


def run(p: Plan, args: argparse.Namespace, out: Path) -> None:
    """Run every method and write the document, timings, table and figures into ``out``."""
    started = time.perf_counter()
    torch.set_num_threads(1)
    config, es = p.config, p.episode_set
    summaries, per_episode, figures = [], {}, []
    for method in dict.fromkeys(args.methods):
        records, pairs = run_method(method, es, p.models.get(method, []), p.highs, config, args.planner_seed)
        summary = summarize(method, records, config)
        summaries.append(summary)
        per_episode[method] = records
        figures.append((method, pairs))
        a, b = summary["non_uniform"], summary["uniform"]
        print(
            f"{method}: sensing share of the high-information landmark {a['sensing_share']:.3f} "
            f"(uniform {b['sensing_share']:.3f}); clearly less in {summary['clearly_less_fraction']:.0%} of episodes "
            f"(target {config.target:.0%}); last or never {a['last_or_never_fraction']:.0%} "
            f"(uniform {b['last_or_never_fraction']:.0%})",
            flush=True,
        )
    if args.figure_episodes:
        for method, pairs in figures:
            title = f"{method}: high-information landmark (green) at {config.high_info:g}, others {config.base_info:g}"
            save_pairs_figure(
                out / f"prioritization_{method}.png", pairs, p.highs, es.task(), title, args.figure_episodes
            )
    document = {
        "settings": asdict(config)
        | {
            "landmarks": es.n_landmarks,
            "high_landmark": args.high_landmark,
            "episodes_file": str(args.episodes),
            "model_seeds": args.seeds,
        },  # fmt: skip
        "summary": summaries,
        "episodes": per_episode,
    }
    atomic_write_json(out / "prioritization.json", document)
    atomic_write_json(out / "timings.json", {"runtime_s": round(time.perf_counter() - started, 1)})
    atomic_write_text(out / "prioritization.md", markdown(summaries, config, es.n_landmarks))


def main(argv: list[str] | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr for a bad flag or input (nothing written)."""
    return cli.handle_interrupts(lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        cli.check_output(args.out)
        p = plan(args)
    except ValueError as exc:
        return cli.fail(exc)
    try:
        cli.write_staged(args.out, lambda stage: run(p, args, stage))
    except cli.RUN_ERRORS as exc:
        return cli.fail(exc)
    print(f"wrote {args.out / 'prioritization.json'}, timings.json and prioritization.md")
    return 0
