"""Committed result summaries: what ``docs/results/*.json`` keeps of an evaluation's output.

Each importer reads an evaluation's output (a ``results.json``, or the committed policies'
manifests), keeps the figures the docs' tables need (the per-episode lists dropped, paths
from the checkout's root) and records the command and commit that made them.
:mod:`policies.experiments.tables` renders the docs' tables from these summaries and runs
the imports from its command line.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.io import atomic_write_json

REPO_ROOT = Path(__file__).resolve().parents[2]
RESULTS_DIR = REPO_ROOT / "docs" / "results"

TRANSFER_COMMAND = (
    "python scripts/transfer_eval.py --methods ppo-att-square ppo-att-twin-harsh oracle icr greedy random "
    "--workers 2 --out outputs/transfer"
)

EXPLORATION_COMMAND = (
    "python scripts/exploration_eval.py --episodes policies/pretrained/exploration_episodes.json "
    "--out outputs/exploration"
)


class TableError(ValueError):
    """A document or a summary the writer cannot use (unknown table, missing file, unclosed block)."""


def _repo_relative(path: str) -> str:
    """A path recorded by an evaluation, from the checkout's root (the summary must not name a machine)."""
    parts = Path(path).parts
    for anchor in ("policies", "outputs", "runs", "assets"):
        if anchor in parts:
            return str(Path(*parts[parts.index(anchor) :]))
    return path


def git_commit(root: Path = REPO_ROOT) -> str | None:
    """The checkout's short commit hash, or None outside a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True)
    except OSError:
        return None
    return out.stdout.strip() or None


def _without_episodes(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in row.items() if k != "episodes"} for row in rows]


def transfer_summary(results: dict[str, Any]) -> dict[str, Any]:
    """The committed summary of a transfer evaluation's ``results.json``: its rows without the per-episode lists.

    Args:
        results: The evaluation's ``results.json`` document.

    Returns:
        The evaluation's settings, ``results`` (every row's summary figures), ``twin`` (the
        twin's ratios) and ``ranking``, as the evaluation wrote them.

    """
    settings = {k: results[k] for k in ("methods", "fidelity", "envs", "depth_noise_std", "twin_tolerance")}
    return {
        "model": _repo_relative(results["model"]),
        "episodes_file": _repo_relative(results["episodes_file"]),
        **settings,
        "results": _without_episodes(results["results"]),
        "twin": results["twin"],
        "ranking": results["ranking"],
    }


def exploration_summary(results: dict[str, Any]) -> dict[str, Any]:
    """The committed summary of an exploration evaluation's ``results.json``: everything but ``per_episode``.

    Args:
        results: The evaluation's ``results.json`` document.

    Returns:
        ``rows``, ``paired`` and the mean coverage and reward terms over time, as the
        evaluation wrote them; paths from the checkout's root.

    """
    out = {k: v for k, v in results.items() if k != "per_episode"}
    out["episodes_file"] = _repo_relative(results["episodes_file"])
    for key in ("models", "pretrained"):
        out[key] = {name: _repo_relative(path) for name, path in results[key].items()}
    return out


def read_json(path: Path) -> dict[str, Any]:
    """An evaluation's ``results.json``."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def read_joint_models(folder: Path) -> dict[str, Any]:
    """The manifests and training states of the committed joint policies under ``folder`` (``ppo-joint-rho*/seed*``)."""
    models = []
    for run in sorted(Path(folder).glob("ppo-joint-rho*/seed*")):
        models.append({
            "manifest": read_json(run / "manifest.json"),
            "train_state": read_json(run / "train_state.json"),
        })  # fmt: skip
    if not models:
        raise FileNotFoundError(folder)
    return {"models": models}


def joint_models_summary(document: dict[str, Any]) -> dict[str, Any]:
    """One row per committed joint policy: its training budget and time and its best validation.

    Args:
        document: :func:`read_joint_models`'s manifests and training states.

    Returns:
        ``models``: rows of ρ, seed, steps, wall time, the step of the kept model and its
        validation (mean, and per set: reward, coverage, MAE), sorted by ρ and seed.

    """
    rows = []
    for model in document["models"]:
        manifest, state = model["manifest"], model["train_state"]
        best = next(e for e in state["evaluations"] if e["steps"] == state["best_steps"])
        rows.append({
            "rho": manifest["rho"],
            "seed": manifest["seed"],
            "steps": manifest["steps"],
            "wall_time_s": manifest["wall_time_s"],
            "best_steps": state["best_steps"],
            "best_reward_mean": best["reward_mean"],
            "validation": {
                name: {k: figures[k] for k in ("reward_mean", "coverage", "mae")}
                for name, figures in best["per_count"].items()
            },
        })  # fmt: skip
    return {"models": sorted(rows, key=lambda r: (r["rho"], r["seed"]))}


@dataclass(frozen=True)
class Importer:
    """How an evaluation's output becomes a committed summary.

    Attributes:
        summary: The output's document → the summary's figures.
        command: The command that makes the output (recorded unless another is given).
        read: The output's path → its document.

    """

    summary: Callable[[dict[str, Any]], dict[str, Any]]
    command: str
    read: Callable[[Path], dict[str, Any]] = read_json


JOINT_MODELS_COMMAND = "python -m policies.experiments.tables --import-joint-models policies/pretrained"

IMPORTERS: dict[str, Importer] = {
    "transfer": Importer(transfer_summary, TRANSFER_COMMAND),
    "exploration": Importer(exploration_summary, EXPLORATION_COMMAND),
    "joint-models": Importer(joint_models_summary, JOINT_MODELS_COMMAND, read_joint_models),
}


def import_results(
    kind: str,
    results_path: Path,
    results_dir: Path = RESULTS_DIR,
    command: str | None = None,
    commit: str | None = None,
) -> Path:
    """Write ``results_dir/<kind>.json`` from an evaluation's output; the path written.

    Args:
        kind: A key of :data:`IMPORTERS` (``"transfer"``, ``"exploration"``, ``"joint-models"``).
        results_path: The evaluation's ``results.json`` (for ``"joint-models"``: the folder of the
            committed policies).
        results_dir: Folder of the committed summaries.
        command: The command that produced the results (default: the importer's).
        commit: The commit it ran at (default: the checkout's current commit).

    Raises:
        TableError: The results file is missing, not JSON or not of this kind.

    """
    importer = IMPORTERS[kind]
    try:
        figures = importer.summary(importer.read(Path(results_path)))
    except FileNotFoundError:
        raise TableError(f"results file {results_path} is missing") from None
    except json.JSONDecodeError as e:
        raise TableError(f"results file {results_path} is not JSON: {e}") from None
    except (KeyError, TypeError, StopIteration) as e:
        raise TableError(f"results file {results_path} is not a {kind} evaluation's output (no {e})") from None
    out = Path(results_dir) / f"{kind}.json"
    source = {"command": command or importer.command, "commit": commit or git_commit()}
    atomic_write_json(out, {"source": source, **figures})
    return out
