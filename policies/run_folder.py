"""A run folder's files: the checkpoint zip (the model with its training state inside), cleanup and export.

A run folder holds:

``checkpoint.zip``
    The latest model, with the training state (step count, evaluations, best
    model's step, wall time, the run's identity) inside the same zip
    as the member :data:`STATE_MEMBER`: one atomic
    file, so the model and its state are always written together.
``model.zip``
    The best model on the validation episodes, written right after the checkpoint
    that records it; a resume rewrites it from that checkpoint if a kill came between.
``manifest.json``
    Written last, when the run has reached its step budget and has been
    evaluated at its final step: the mark of a complete run.
``tb/``
    TensorBoard logs.
``.active-perception-lock``
    While a process trains in the folder: its pid, under an advisory lock
    (:func:`sim.io.folder_lock`), so a second process on the same folder is
    refused at once; a killed run's lock is taken over by the next.
"""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path
from typing import Any

from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from sim.io import atomic_write, atomic_write_json, read_json_file, remove_temporaries, save_model

__all__ = [
    "RUN_FILES",
    "STATE_MEMBER",
    "clear_run",
    "export_policy",
    "export_run",
    "load_checkpoint",
    "read_checkpoint_state",
    "remove_run_temporaries",
    "save_checkpoint",
    "saved_steps",
    "start_from",
]

STATE_MEMBER = "train_state.json"
"""Name of the training state inside ``checkpoint.zip`` (and beside an exported model)."""

RUN_FILES = ("manifest.json", "checkpoint.zip", "model.zip", "train_state.json", "tb")
"""What a run folder holds (``train_state.json``: beside checkpoints of an earlier format), in removal order."""


def save_checkpoint(model: PPO, path: Path, state: dict[str, Any]) -> None:
    """Save ``model`` with the training ``state`` inside, as one atomic file."""

    def write(tmp: Path) -> None:
        model.save(tmp)
        with zipfile.ZipFile(tmp, "a") as archive:
            archive.writestr(STATE_MEMBER, json.dumps(state, indent=2) + "\n")

    atomic_write(path, write, suffix=".zip")


def read_checkpoint_state(path: str | Path) -> dict[str, Any]:
    """The training state stored inside the checkpoint ``path``.

    Raises:
        ValueError: If the file is not a readable zip, holds no training state
            (an older checkpoint format) or a corrupt one; the message names the file.

    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            if STATE_MEMBER not in archive.namelist():
                raise ValueError(
                    f"checkpoint {path} holds no training state (an older format); start over with --fresh"
                )
            state = json.loads(archive.read(STATE_MEMBER).decode("utf-8"))
    except (OSError, zipfile.BadZipFile, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"checkpoint {path} is corrupt ({_one_line(exc)}); start over with --fresh") from None
    if not isinstance(state, dict) or not isinstance(state.get("steps"), int) or "run" not in state:
        raise ValueError(f"checkpoint {path} holds a corrupt training state; start over with --fresh")
    return state


def saved_steps(path: str | Path) -> int | None:
    """The step count of the SB3 model saved in ``path``, or None if it is missing or unreadable."""
    try:
        with zipfile.ZipFile(path) as archive:
            return int(json.loads(archive.read("data"))["num_timesteps"])
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return None


def load_checkpoint(path: Path, env: VecEnv) -> PPO:
    """Load the checkpoint ``path`` on ``env``.

    Raises:
        ValueError: If it cannot be loaded; the message names the file.

    """
    try:
        model = PPO.load(path, env=env, device="cpu")
    except Exception as exc:  # SB3 and torch raise many kinds on a damaged file
        raise ValueError(f"checkpoint {path} cannot be loaded ({_one_line(exc)}); start over with --fresh") from None
    model._last_obs = None  # the environment is new: learn() resets it
    return model


def start_from(model: PPO, path: Path) -> None:
    """Give a new ``model`` the weights and optimizer state of the trained model at ``path`` (fine-tuning).

    Raises:
        ValueError: If ``path`` is no SB3 model of the same network (the message names it).

    """
    try:
        model.set_parameters(str(path), exact_match=True, device="cpu")
    except (RuntimeError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        network = type(model.policy).__name__
        raise ValueError(f"--init-from {path} is not a model of this network ({network}): {exc}") from exc


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def remove_run_temporaries(out: Path) -> list[Path]:
    """Delete the temporary files that killed writes left in the run folder ``out``.

    Those of :mod:`sim.io` (``.tmp-*``) and those of the earlier naming
    (``.train_state.json.<random>``, ``.checkpoint.tmp.zip``, ...).
    """
    removed = remove_temporaries(out)
    for name in RUN_FILES:
        stem = name.split(".")[0]
        for p in [*out.glob(f".{name}.*"), out / f".{stem}.tmp.zip"]:
            if p.is_file():
                p.unlink()
                removed.append(p)
    return removed


def clear_run(out: Path) -> None:
    """Remove a previous run's files from ``out``, the manifest first.

    Without its manifest the old run no longer looks complete, so a reader never
    takes a mix of the old run and the new one for a finished run.
    """
    for name in RUN_FILES:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)


def export_policy(checkpoint: Path, dest: Path) -> None:
    """Copy a trained model for distribution, without its optimizer moments and last observations.

    The Adam moments are only needed to continue training and triple the size of
    a checkpoint; so are the last rollout's observations. The exported file loads
    with plain ``PPO.load`` and acts identically. Written atomically.
    """
    model = PPO.load(checkpoint, device="cpu")
    # The last rollout's observations are saved with a model and only seed further training;
    # for the exploration task (64 maps of 1800 values) they are most of the file.
    model._last_obs = None
    model._last_original_obs = None
    policy = model.policy
    policy.optimizer = policy.optimizer_class(policy.parameters(), lr=model.lr_schedule(1), **policy.optimizer_kwargs)
    dest.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, dest)


def export_run(out: Path, dest: Path) -> dict[str, Any]:
    """Export the best model of the complete run in ``out`` to ``dest`` (a ``model.zip`` path).

    Beside it go ``train_state.json`` (the run's evaluations) and, last, its
    ``manifest.json`` with ``exported_from`` added; each is written atomically,
    so a destination with a manifest is complete.

    Returns:
        The exported manifest.

    Raises:
        ValueError: If the run is not complete.

    """
    manifest_path = out / "manifest.json"
    if not manifest_path.is_file():
        raise ValueError(f"run {out} is not complete (no manifest.json); rerun its training to complete it")
    manifest = read_json_file(manifest_path, "manifest")
    state = read_checkpoint_state(out / "checkpoint.zip")
    export_policy(out / "model.zip", dest)
    atomic_write_json(dest.with_name(STATE_MEMBER), state)
    manifest["exported_from"] = str(out / "model.zip")
    atomic_write_json(dest.with_name("manifest.json"), manifest)
    return manifest
