"""The one writer of the result tables in the docs: Markdown blocks generated from committed summaries.

A table in ``docs/*.md`` or the README is a block

    <!-- table: NAME -->
    | ... generated rows ... |
    <!-- /table -->

whose lines between the two markers this module writes from the summary file that
:data:`TABLES` names for ``NAME``, under ``docs/results/``. Nothing else in a document
is touched, so the prose around a table stays hand-written. Every table, here and in the
experiments' own reports, is columns over rows rendered by :func:`sim.markdown.markdown_table`.

    python -m policies.experiments.tables            # rewrite every block (each file atomically)
    python -m policies.experiments.tables --check    # exit 1 naming each stale block, 0 when all match
    python -m policies.experiments.tables --import-transfer outputs/transfer/results.json
    python -m policies.experiments.tables --import-exploration outputs/exploration/results.json
    python -m policies.experiments.tables --import-joint-models policies/pretrained

An import (:mod:`policies.experiments.summaries`) turns an evaluation's output into its
committed summary ``docs/results/<kind>.json`` and then rewrites the blocks, so a new
evaluation reaches the docs with one command. Exit status 2 with one line on stderr for a
block naming an unknown table, a missing or unreadable summary or an unclosed block.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from policies.experiments.summaries import IMPORTERS, RESULTS_DIR, TableError, import_results
from sim.io import atomic_write_text
from sim.markdown import MISSING, Column, cell, markdown_table

DOCS_DIR = Path(__file__).resolve().parents[2] / "docs"
FIX_COMMAND = "python -m policies.experiments.tables"

BLOCK = re.compile(r"^<!-- table: (?P<name>[A-Za-z0-9_.-]+) -->\n(?P<body>.*?)^<!-- /table -->$", re.M | re.S)
OPENING = re.compile(r"^<!-- table: (?P<name>\S*) -->$", re.M)


@dataclass(frozen=True)
class Table:
    """A generated table: the summary file it reads and the function that renders it.

    Attributes:
        source: File name under the results folder.
        render: Summary document → the block's Markdown (every line ending in a newline).

    """

    source: str
    render: Callable[[dict[str, Any]], str]


def _transfer_rows(summary: dict[str, Any]) -> dict[tuple[str, str, str | None, int], dict[str, Any]]:
    return {(r["env"], r["method"], r["fidelity"], r["landmarks"]): r for r in summary["results"]}


def _presets_and_counts(summary: dict[str, Any]) -> list[tuple[str, int]]:
    counts = sorted({r["landmarks"] for r in summary["results"]})
    return [(fidelity, n) for fidelity in summary["fidelity"] for n in counts]


def transfer_policy_table(summary: dict[str, Any]) -> str:
    """The first method (the policy under test) in 2-D, in each preset's twin and in MuJoCo, per preset and count.

    Args:
        summary: The transfer summary (``docs/results/transfer.json``).

    Returns:
        The Markdown table: sensed info, detections, MAE, the twin's ratios to MuJoCo
        (detections, sensed info, MAE) and the two NEES with the first one's 95 % interval.

    """
    method = summary["methods"][0]
    rows = _transfer_rows(summary)
    twins = {(t["method"], t["fidelity"], t["landmarks"]): t for t in summary["twin"]}

    def detections(r: dict[str, Any] | None) -> str:
        return MISSING if r is None else f"{r['detections_mean']:.1f} ({r['detections_in_fov_mean']:.1f})"

    def within(ratio: dict[str, Any] | None) -> str:
        if ratio is None:
            return MISSING
        figures = ", ".join(f"{ratio[k]:.2f}" for k in ("detections_ratio", "sensed_info_ratio", "mae_ratio"))
        return f"{'yes' if ratio['within_target'] else 'no'} ({figures})"

    def get(line: dict[str, Any], side: str, key: str, spec: str = ".2f") -> str:
        r = line[side]
        return cell(None if r is None else r[key], spec)

    def nees(line: dict[str, Any]) -> str:
        mj = line["mujoco"]
        low, high = mj["nees_interval"]
        return f"{cell(mj['nees_mean'], '.2f')} / {cell(mj['nees_image_mean'], '.2f')} [{low:.2f}, {high:.2f}]"

    def line(fidelity: str, n: int) -> dict[str, Any]:
        return {
            "fidelity": fidelity,
            "n": n,
            "2d": rows[("2d", method, None, n)],
            "mujoco": rows[("mujoco", method, fidelity, n)],
            "twin": rows.get(("twin", method, fidelity, n)),
            "ratio": twins.get((method, fidelity, n)),
        }

    def sensed(line: dict[str, Any]) -> str:
        return " / ".join(get(line, side, "sensed_info_mean") for side in ("2d", "twin", "mujoco"))

    def both(line: dict[str, Any]) -> str:
        return f"{detections(line['twin'])} / {detections(line['mujoco'])}"

    def mae(line: dict[str, Any]) -> str:
        return f"{get(line, 'twin', 'mae', '.3f')} / {get(line, 'mujoco', 'mae', '.3f')}"

    lines = [line(fidelity, n) for fidelity, n in _presets_and_counts(summary)]
    columns = [
        Column("preset", "fidelity"),
        Column("n", "n"),
        Column("sensed info 2-D / twin / MuJoCo", sensed),
        Column("detections (in FoV) twin / MuJoCo", both),
        Column("MAE twin / MuJoCo", mae),
        Column(f"twin within ±{summary['twin_tolerance'] * 100:.0f} %", lambda line: within(line["ratio"])),
        Column("NEES / image NEES [95 % interval]", nees),
    ]
    return markdown_table(columns, lines)


def transfer_methods_table(summary: dict[str, Any]) -> str:
    """Sensed info / MAE in MuJoCo of every method, per preset and count.

    Args:
        summary: The transfer summary (``docs/results/transfer.json``).

    Returns:
        The Markdown table, one column per method in the evaluation's order.

    """
    methods = summary["methods"]
    rows = _transfer_rows(summary)

    def method_column(method: str) -> Column:
        def text(key: tuple[str, int]) -> str:
            r = rows[("mujoco", method, *key)]
            return f"{cell(r['sensed_info_mean'], '.2f')} / {cell(r['mae'], '.3f')}"

        return Column(method, text)

    columns = [Column("preset", lambda key: key[0]), Column("n", lambda key: key[1]), *map(method_column, methods)]
    return markdown_table(columns, _presets_and_counts(summary))


def transfer_reward_table(summary: dict[str, Any]) -> str:
    """The policy under test in 2-D and in MuJoCo at the ``ideal`` preset: reward, its ratio, MAE and its gap.

    Args:
        summary: The transfer summary (``docs/results/transfer.json``).

    Returns:
        The Markdown table, one row per landmark count; the gap is MuJoCo's MAE minus the 2-D one.

    """
    method = summary["methods"][0]
    fidelity = "ideal" if "ideal" in summary["fidelity"] else summary["fidelity"][0]
    rows = _transfer_rows(summary)
    counts = sorted({r["landmarks"] for r in summary["results"]})
    lines = [(rows[("2d", method, None, n)], rows[("mujoco", method, fidelity, n)]) for n in counts]

    def spread(r: dict[str, Any]) -> str:
        return f"{r['reward_mean']:.2f} ± {r['reward_std']:.2f}"

    columns = [
        Column("landmarks", lambda pair: pair[1]["landmarks"]),
        Column("2-D reward", lambda pair: spread(pair[0])),
        Column("MuJoCo reward", lambda pair: spread(pair[1])),
        Column("ratio (≥ 0.90)", lambda pair: pair[1]["reward_mean"] / pair[0]["reward_mean"], ".3f"),
        Column("2-D MAE", lambda pair: pair[0]["mae"], ".3f"),
        Column("MuJoCo MAE", lambda pair: pair[1]["mae"], ".3f"),
        Column("MAE gap (≤ 0.05)", lambda pair: f"{pair[1]['mae'] - pair[0]['mae']:+.3f}".replace("-", "−")),
    ]
    return markdown_table(columns, lines)


def exploration_table(summary: dict[str, Any]) -> str:
    """The committed joint policies beside the baselines, per ρ.

    The committed policies (methods named ``ppo-*``) come first in each ρ, their names in
    bold; bold too are the best reward at each ρ, the best coverage at the smallest ρ and
    the best MAE at the largest, the two ends of the paper's Fig. 5 contrast.

    Args:
        summary: The exploration summary (``docs/results/exploration.json``).

    Returns:
        The Markdown table: coverage, map error, MAE, joint reward and its unweighted terms.

    """
    rows = summary["rows"]
    rhos = list(dict.fromkeys(r["rho"] for r in rows))
    ordered = []
    for rho in rhos:
        group = [r for r in rows if r["rho"] == rho]
        group = [r for r in group if r["method"].startswith("ppo")] + [
            r for r in group if not r["method"].startswith("ppo")
        ]
        best = {
            "reward_mean": max(r["reward_mean"] for r in group),
            "coverage": max(r["coverage"] for r in group) if rho == min(rhos) else None,
            "mae": min(r["mae"] for r in group) if rho == max(rhos) else None,
        }
        ordered += [(r, best) for r in group]

    def bold(key: str, spec: str) -> Column:
        def text(line: tuple[dict[str, Any], dict[str, Any]]) -> str:
            r, best = line
            value = format(r[key], spec)
            return f"**{value}**" if r[key] == best[key] else value

        return Column({"reward_mean": "reward", "coverage": "coverage", "mae": "MAE"}[key], text)

    def method(line: tuple[dict[str, Any], dict[str, Any]]) -> str:
        name = line[0]["method"]
        return f"**{name}**" if name.startswith("ppo") else name

    columns = [
        Column("method", method),
        Column("ρ", lambda line: line[0]["rho"]),
        bold("coverage", ".3f"),
        Column("map error", lambda line: line[0]["map_error"], ".3f"),
        bold("mae", ".3f"),
        bold("reward_mean", ".2f"),
        Column("Σ r_land", lambda line: line[0]["reward_land"], ".2f"),
        Column("Σ r_map", lambda line: line[0]["reward_map"], ".1f"),
    ]
    return markdown_table(columns, ordered)


def load_summary(results_dir: Path, source: str) -> dict[str, Any]:
    """Read one summary file; a missing or malformed one is a :class:`TableError` naming it."""
    path = results_dir / source
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise TableError(f"results file {path} is missing") from None
    except json.JSONDecodeError as e:
        raise TableError(f"results file {path} is not JSON: {e}") from None


def render_text(text: str, results_dir: Path, where: str = "<text>") -> tuple[str, list[str]]:
    """Regenerate every table block of a document.

    Args:
        text: The document.
        results_dir: Folder of the summary files.
        where: The document's name, for error messages.

    Returns:
        The document with every block's body regenerated, and the names of the blocks whose body changed.

    Raises:
        TableError: A block names an unknown table, its summary is missing, or a block is not closed.

    """
    closed = {m.start() for m in BLOCK.finditer(text)}
    for m in OPENING.finditer(text):
        if m.start() not in closed:
            line = text.count("\n", 0, m.start()) + 1
            raise TableError(f"{where}:{line}: table block {m['name']!r} has no closing <!-- /table -->")
    summaries: dict[str, dict[str, Any]] = {}
    stale: list[str] = []

    def regenerate(m: re.Match[str]) -> str:
        name = m["name"]
        table = TABLES.get(name)
        if table is None:
            line = text.count("\n", 0, m.start()) + 1
            known = ", ".join(sorted(TABLES))
            raise TableError(f"{where}:{line}: unknown table {name!r} (known: {known})")
        if table.source not in summaries:
            summaries[table.source] = load_summary(results_dir, table.source)
        body = table.render(summaries[table.source])
        if body != m["body"]:
            stale.append(name)
        return f"<!-- table: {name} -->\n{body}<!-- /table -->"

    return BLOCK.sub(regenerate, text), stale


def documents(docs_dir: Path) -> list[Path]:
    """The Markdown documents that may hold table blocks: ``docs_dir/*.md``, sorted, and the README beside it."""
    readme = docs_dir.parent / "README.md"
    return sorted(docs_dir.glob("*.md")) + ([readme] if readme.is_file() else [])


def stale_blocks(docs_dir: Path = DOCS_DIR, results_dir: Path = RESULTS_DIR) -> list[str]:
    """``"FILE: NAME"`` for each block whose committed body differs from what the summaries give."""
    out = []
    for path in documents(docs_dir):
        _, stale = render_text(path.read_text(encoding="utf-8"), results_dir, str(path))
        out += [f"{path}: {name}" for name in stale]
    return out


def write_tables(docs_dir: Path = DOCS_DIR, results_dir: Path = RESULTS_DIR) -> list[Path]:
    """Rewrite the stale blocks of every document in place (each file atomically); the files written."""
    rendered = []
    for path in documents(docs_dir):
        text, stale = render_text(path.read_text(encoding="utf-8"), results_dir, str(path))
        if stale:
            rendered.append((path, text))
    # Every document renders before the first is written, so an error leaves all of them as they were.
    for path, text in rendered:
        atomic_write_text(path, text)
    return [path for path, _ in rendered]


def joint_models_table(summary: dict[str, Any]) -> str:
    """The committed joint policies' training: steps, wall time, the kept model's step and validation.

    Args:
        summary: The joint models' summary (``docs/results/joint-models.json``).

    Returns:
        The Markdown table, one row per ρ and seed.

    """

    def validation(part: str, key: str, spec: str) -> Column:
        header = part + {"reward_mean": "", "coverage": " coverage", "mae": " MAE"}[key]
        return Column(header, lambda r: r["validation"][part][key], spec)

    columns = [
        Column("ρ", "rho"),
        Column("seed", "seed"),
        Column("steps", "steps", ","),
        Column("wall (min)", lambda r: r["wall_time_s"] / 60, ".1f"),
        Column("best at step", "best_steps", ","),
        Column("best val. reward (mean)", "best_reward_mean", ".2f"),
        validation("train", "reward_mean", ".2f"),
        validation("far", "reward_mean", ".2f"),
        validation("far", "coverage", ".3f"),
        validation("far", "mae", ".3f"),
    ]
    return markdown_table(columns, summary["models"])


TABLES: dict[str, Table] = {
    "transfer-policy": Table("transfer.json", transfer_policy_table),
    "transfer-methods": Table("transfer.json", transfer_methods_table),
    "transfer-reward": Table("transfer.json", transfer_reward_table),
    "exploration": Table("exploration.json", exploration_table),
    "joint-models": Table("joint-models.json", joint_models_table),
}


def _dest(kind: str) -> str:
    return "import_" + kind.replace("-", "_")


def build_parser() -> argparse.ArgumentParser:
    """The command-line flags."""
    p = argparse.ArgumentParser(prog=FIX_COMMAND, description=__doc__.split("\n")[0])
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 naming each stale block")
    p.add_argument("--docs", type=Path, default=DOCS_DIR, help="folder of the documents (default: docs/)")
    p.add_argument("--results", type=Path, default=RESULTS_DIR, help="folder of the summaries (default: docs/results/)")
    for kind in IMPORTERS:
        p.add_argument(f"--import-{kind}", type=Path, metavar="PATH", dest=_dest(kind),
                       help=f"first write {kind}.json from a {kind} evaluation's output")  # fmt: skip
    p.add_argument(
        "--command", default=None, help="the command that made the imported results (default: the usual one)"
    )
    p.add_argument("--commit", default=None, help="the commit they ran at (default: the checkout's)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: 0 when done or all blocks match, 1 when ``--check`` finds a stale block, 2 on an error."""
    args = build_parser().parse_args(argv)
    try:
        imports = [(kind, getattr(args, _dest(kind))) for kind in IMPORTERS]
        imports = [(kind, path) for kind, path in imports if path is not None]
        if imports and args.check:
            raise TableError("an import writes a summary; it does not go with --check")
        for kind, path in imports:
            print(f"wrote {import_results(kind, path, args.results, args.command, args.commit)}")
        if args.check:
            stale = stale_blocks(args.docs, args.results)
            for block in stale:
                print(f"stale table {block}", file=sys.stderr)
            if stale:
                print(f"regenerate them with: {FIX_COMMAND}", file=sys.stderr)
                return 1
            return 0
        for path in write_tables(args.docs, args.results):
            print(f"wrote {path}")
    except TableError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
