"""Sweep files: parse and check them, expand them into training runs, and tabulate what the runs reached.

A sweep is a TOML file (``scripts/sweeps/*.toml``) of model families; each trial it
expands into is one run of the project's training loop (:func:`policies.training.train`,
docs/METHOD.md §5) in ``<sweep folder>/runs/<trial name>``, with the checkpoints,
best model and manifest that ``scripts/train.py`` writes, so a trial resumes from its
own checkpoint and can be rerun by hand with the ``scripts/train.py`` command in its
manifest. This module is pure: no scheduler, no processes. ``scripts/sweep.py`` runs the
trials (on Ray Tune) and builds the results with :func:`results_rows`,
:func:`results_markdown` and :func:`save_curves`.

The file::

    [sweep]
    name = "lr"              # required
    steps = 200_000          # required: environment steps per trial
    search = "grid"          # "grid" (default): every combination; "random": `samples` draws per combination
    samples = 4              # random search: draws of the distributions per grid combination
    seed = 0                 # random search: seed of the draws
    max_failures = 2         # restarts of a failed trial (each resumes from its checkpoint)
    cpus_per_trial = 1       # default: the trial's torch_threads (at least 1)
    target_reward = 30.27    # optional: the results give each trial's first validation at or above it

    [ppo]                    # PPO settings of every family (fields of policies.settings.PPOSettings)
    torch_threads = 1
    learning_rate = [1e-3, 2e-3]               # a list is a grid axis
    # learning_rate = { loguniform = [1e-4, 1e-2] }   # random search: uniform, loguniform, randint, choice

    [task]                   # task options of every family: horizon, bound, fov_shape, fov_size,
    motion_noise = [0.0, 0.2]   # motion_noise, high_info_prob, count_sampling, advantage_norm (train.py's flags)

    [[family]]
    name = "ppo-att"         # required: the family's folder
    model = "ppo-att"        # required: ppo-att, ppo-mlp or ppo-joint (a list: an axis)
    landmarks = [3, 5, 8]    # required: counts (an axis); a nested list [3, 4, 5] is one mixed-count run
    seeds = [0, 10, 100]     # default [0]
    ppo = { n_epochs = 5 }   # this family's PPO settings over [ppo]'s
    task = { fov_shape = "square", fov_size = 2.0 }
    steps = 300_000          # this family's steps over [sweep]'s
    init_from = "ppo-att-square"   # fine-tune: each trial starts from the committed model of this
                                   # family with its counts and seed (policies/pretrained/<family>/n<N>/seed<S>)

A ``ppo-joint`` family trains the joint exploration network (``scripts/train.py --task
exploration``, docs/METHOD.md §8) from the exploration settings
(:data:`policies.tasks.exploration.EXPLORATION_SETTINGS`) under the file's PPO
settings; its task options are ``rho``, ``cluster_prob``, ``cluster_size`` and
``tile`` (the landmark task's options are refused there, and these elsewhere), and its
``landmarks`` is one count.

A trial's name is ``<family>/n<counts>/seed<S>``, with ``/<key>=<value>,...`` for the
settings that vary within its family, so the committed families' runs lie where
``scripts/train.py`` puts them.

Why one module: the file format's checks, its expansion into trials and the results'
tables are one format's reader and writer; the scheduler is elsewhere (``policies.experiments.sweep``).
"""

from __future__ import annotations

import itertools
import math
import shlex
import tomllib
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from policies.checkpoints import checkpoint_path
from policies.episodes import PRETRAINED_DIR
from policies.run import TrainRun, make_run, project_relative
from policies.run_folder import read_checkpoint_state
from policies.settings import PPOSettings, flag_name, with_overrides
from policies.tasks import TASKS, Task, task_of_model
from policies.tasks.landmark import ADVANTAGE_NORMS
from sim.config import FOV_SHAPES
from sim.io import read_json_file, save_figure
from sim.markdown import Column, markdown_table
from sim.vec_env import COUNT_SAMPLINGS

SWEEPS_PACKAGE = "sweep_files"
"""Name of the sweep-file folder inside ``policies/`` of an installed wheel (``pyproject.toml`` maps
``scripts/sweeps/`` there)."""


def find_sweeps_dir() -> Path:
    """The committed sweep files: shipped inside the installed package, else ``scripts/sweeps/`` of the checkout."""
    installed = Path(__file__).resolve().parent / SWEEPS_PACKAGE
    if (installed / "pretrained.toml").is_file():
        return installed
    return Path(__file__).resolve().parents[1] / "scripts" / "sweeps"


SWEEPS_DIR = find_sweeps_dir()
"""The folder of the committed sweep files (``pretrained.toml``, ...)."""

SWEEP_KEYS: dict[str, type | tuple[type, ...]] = {
    "name": str,
    "steps": int,
    "search": str,
    "samples": int,
    "seed": int,
    "max_failures": int,
    "cpus_per_trial": int,
    "target_reward": (int, float),
}
"""Keys of ``[sweep]`` and their TOML types."""

FAMILY_KEYS = ("name", "model", "landmarks", "seeds", "ppo", "task", "steps", "init_from")
"""Keys of a ``[[family]]`` table."""

TOP_KEYS = ("sweep", "ppo", "task", "family")
"""Tables of a sweep file."""

TASK_OPTIONS: dict[str, type | tuple[type, ...]] = {
    key: kind for task in TASKS.values() for key, kind in task.sweep_options.items()
}
"""Task options a sweep may set (each task's :attr:`~policies.tasks.Task.sweep_options`, its
``scripts/train.py`` flags) and their TOML types."""

SWEEP_MODELS: tuple[str, ...] = tuple(m for task in TASKS.values() for m in task.models)
"""Models a family may train."""

PPO_OPTIONS: dict[str, type | tuple[type, ...]] = {
    f.name: (int, float) if typing.get_type_hints(PPOSettings)[f.name] is float else int for f in fields(PPOSettings)
}
"""PPO settings a sweep may set (every field of :class:`PPOSettings`) and their TOML types."""

DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")
"""Random-search distributions: ``{uniform = [low, high]}`` etc.; randint's high is exclusive."""

SEARCHES = ("grid", "random")


class SweepError(ValueError):
    """A sweep file that cannot run; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class Trial:
    """One training run of a sweep.

    Attributes:
        name: Unique, a relative folder: ``<family>/n<counts>/seed<S>[/<key>=<value>,...]``.
        family: The family's name.
        model: ``"ppo-att"``, ``"ppo-mlp"`` or ``"ppo-joint"`` (the exploration task).
        landmarks: Landmark counts (several: one mixed-count model).
        seed: Training seed.
        steps: Environment steps to train for.
        ppo: PPO settings over the task's defaults (:class:`PPOSettings`'s; ``ppo-joint``:
            :data:`~policies.tasks.exploration.EXPLORATION_SETTINGS`).
        task: Task options (the task's :attr:`~policies.tasks.Task.sweep_options`).
        init_from: The committed family (a folder of ``policies/pretrained/``) whose model of
            the same counts and seed the trial starts from (fine-tuning); None: fresh weights.

    """

    name: str
    family: str
    model: str
    landmarks: tuple[int, ...]
    seed: int
    steps: int
    ppo: dict[str, Any] = field(default_factory=dict)
    task: dict[str, Any] = field(default_factory=dict)
    init_from: str | None = None

    @property
    def init_model(self) -> Path | None:
        """The model the trial starts from (:attr:`init_from`'s of its counts and seed), or None."""
        if self.init_from is None:
            return None
        return checkpoint_path(self.init_from, "-".join(map(str, self.landmarks)), self.seed, PRETRAINED_DIR)

    @property
    def task_kind(self) -> Task:
        """The task that trains the trial's model."""
        return task_of_model(self.model)

    def settings(self) -> PPOSettings:
        return with_overrides(self.task_kind.default_settings, **self.ppo)

    def train_args(self, out: str | Path) -> list[str]:
        """The ``scripts/train.py`` arguments of this trial with run folder ``out``."""
        kind = self.task_kind
        head = ["--model", self.model] if kind.name == "landmark" else ["--task", kind.name]
        args = [*head, "--landmarks", *map(str, self.landmarks), "--seed", str(self.seed)]
        args += ["--steps", str(self.steps)]
        for key, value in self.task.items():
            if isinstance(value, bool):
                # The task's switches are plain flags: given when true.
                args += [flag_name(key)] if value else []
            else:
                args += [flag_name(key), str(value)]
        for key, value in self.ppo.items():
            args += [flag_name(key), str(value)]
        if self.init_model is not None:
            args += ["--init-from", str(project_relative(self.init_model))]
        return [*args, "--out", str(out), "--no-progress"]

    def run(self, root: str | Path) -> TrainRun:
        """The trial's :class:`~policies.run.TrainRun` in ``root / name`` (what train.py would build).

        Raises:
            ValueError: For a setting out of its range (naming it), or a name that is
                not a folder path inside ``root``.

        """
        check_trial_name(self.name)
        out = Path(root) / self.name
        kind = self.task_kind
        wrong = sorted(set(self.task) - set(kind.sweep_options))
        if wrong:
            raise ValueError(
                f"task option(s) {', '.join(wrong)} are not options of the {kind.name} task ({self.model})"
            )
        return make_run(
            kind.name,
            {"model": self.model, "landmarks": list(self.landmarks), **self.task},
            seed=self.seed,
            steps=self.steps,
            settings=self.ppo,
            out=out,
            command=shlex.join(["python", "scripts/train.py", *self.train_args(out)]),
            init_from=self.init_model,
        )


def check_trial_name(name: str) -> None:
    """Check that a trial's name is a relative folder path that stays inside the sweep's run folders.

    Raises:
        ValueError: For an empty or absolute name, a backslash, or a part that is empty, ``.`` or ``..``.

    """
    parts = name.split("/")
    if not name or name.startswith("/") or "\\" in name or any(p in ("", ".", "..") for p in parts):
        raise ValueError(
            f"trial name {name!r} would write outside the sweep's run folders "
            "(it must be a relative path without empty, '.' or '..' parts)"
        )


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file.

    Attributes:
        name: The sweep's name.
        path: The file.
        steps: Environment steps per trial.
        search: ``"grid"`` or ``"random"``.
        samples: Random search: draws per grid combination.
        seed: Random search: seed of the draws.
        max_failures: Restarts of a failed trial.
        cpus_per_trial: CPUs a trial holds (None: its torch threads, at least 1).
        trials: The expanded trials, in file order.
        target_reward: Validation reward (nats) whose first crossing the results
            report per trial (None: not reported).

    """

    name: str
    path: Path
    steps: int
    search: str
    samples: int
    seed: int
    max_failures: int
    cpus_per_trial: int | None
    trials: tuple[Trial, ...]
    target_reward: float | None = None

    def trial_cpus(self, trial: Trial) -> int:
        """CPUs to reserve for ``trial``."""
        return self.cpus_per_trial or max(1, trial.settings().torch_threads)


def _type_name(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}
    return "a number" if float in kinds else names[kinds[0]]


def _is(value: Any, kind: type | tuple[type, ...]) -> bool:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if bool in kinds:
        return isinstance(value, bool)
    return not isinstance(value, bool) and isinstance(value, kinds)


class _Checker:
    """Builds one-line errors naming the file and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, what: str) -> SweepError:
        return SweepError(f"{self.path}: {where}: {what}")

    def keys(self, table: Any, where: str, allowed: Sequence[str]) -> dict:
        if not isinstance(table, dict):
            raise self.fail(where, f"must be a table, got {type(table).__name__}")
        unknown = [k for k in table if k not in allowed]
        if unknown:
            raise self.fail(f"{where}.{unknown[0]}", f"unknown key (allowed: {', '.join(allowed)})")
        return table

    def scalar(self, value: Any, where: str, kind: type | tuple[type, ...]) -> Any:
        if not _is(value, kind):
            raise self.fail(where, f"must be {_type_name(kind)}, got {value!r}")
        return value

    def axis(self, value: Any, where: str, kind: type | tuple[type, ...], search: str) -> list[Any] | dict:
        """A setting: a scalar (one value), a non-empty list (a grid axis) or, in a random search, a distribution."""
        if isinstance(value, list):
            if not value:
                raise self.fail(where, "empty list (a grid axis needs at least one value)")
            return [self.scalar(v, f"{where}[{i}]", kind) for i, v in enumerate(value)]
        if isinstance(value, dict):
            if search != "random":
                raise self.fail(where, 'a distribution needs [sweep] search = "random"')
            if len(value) != 1 or next(iter(value)) not in DISTRIBUTIONS:
                raise self.fail(where, f"a distribution is one of {{{' | '.join(DISTRIBUTIONS)} = [...]}}")
            (kind_name, args), = value.items()  # fmt: skip
            if not isinstance(args, list) or not args:
                raise self.fail(f"{where}.{kind_name}", "needs a non-empty list")
            if kind_name == "choice":
                return {"choice": [self.scalar(v, f"{where}.choice[{i}]", kind) for i, v in enumerate(args)]}
            if len(args) != 2 or not all(_is(a, (int, float)) for a in args) or not args[0] < args[1]:
                raise self.fail(f"{where}.{kind_name}", f"needs [low, high] with low < high, got {args!r}")
            if kind_name == "loguniform" and args[0] <= 0:
                raise self.fail(f"{where}.{kind_name}", "needs low > 0")
            if kind_name == "randint" and not all(_is(a, int) for a in args):
                raise self.fail(f"{where}.{kind_name}", "needs integer bounds")
            if kind_name in ("uniform", "loguniform") and kind is int:
                raise self.fail(where, f"is an integer setting: use randint or choice, not {kind_name}")
            return {kind_name: args}
        return [self.scalar(value, where, kind)]


def _draw(distribution: dict, rng: np.random.Generator) -> Any:
    (kind, args), = distribution.items()  # fmt: skip
    if kind == "choice":
        return args[int(rng.integers(len(args)))]
    if kind == "randint":
        return int(rng.integers(args[0], args[1]))
    if kind == "uniform":
        return float(rng.uniform(args[0], args[1]))
    return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))


def _value_text(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _family_trials(check: _Checker, family: dict, index: int, shared: Mapping[str, dict], sweep: dict) -> list[Trial]:
    where = f"family[{index}]"
    check.keys(family, where, FAMILY_KEYS)
    for key in ("name", "model", "landmarks"):
        if key not in family:
            raise check.fail(where, f"missing key {key!r}")
    name = check.scalar(family["name"], f"{where}.name", str)
    if not name or any(c in name for c in "/\\ ") or name.startswith("."):
        raise check.fail(f"{where}.name", f"must be a folder name without /, \\ or spaces, got {name!r}")
    search = sweep["search"]
    models = check.axis(family["model"], f"{where}.model", str, "grid")
    for m in models:
        if m not in SWEEP_MODELS:
            raise check.fail(f"{where}.model", f"must be one of {', '.join(SWEEP_MODELS)}, got {m!r}")
    raw_counts = family["landmarks"]
    raw_counts = raw_counts if isinstance(raw_counts, list) else [raw_counts]
    if not raw_counts:
        raise check.fail(f"{where}.landmarks", "empty list (a grid axis needs at least one value)")
    counts: list[tuple[int, ...]] = []
    for i, c in enumerate(raw_counts):
        mixed = c if isinstance(c, list) else [c]
        if not mixed:
            raise check.fail(f"{where}.landmarks[{i}]", "empty list (a mixed-count run needs counts)")
        for n in mixed:
            if not _is(n, int) or n < 1:
                raise check.fail(f"{where}.landmarks[{i}]", f"must be a positive integer, got {n!r}")
        counts.append(tuple(sorted(set(mixed))))
    seeds = check.axis(family.get("seeds", [0]), f"{where}.seeds", int, "grid")
    steps = check.scalar(family.get("steps", sweep["steps"]), f"{where}.steps", int)
    if steps < 1:
        raise check.fail(f"{where}.steps", f"must be an integer >= 1, got {steps}")
    init_from = family.get("init_from")
    if init_from is not None:
        check.scalar(init_from, f"{where}.init_from", str)
        if not (PRETRAINED_DIR / init_from).is_dir():
            raise check.fail(f"{where}.init_from", f"no committed family {init_from!r} in {PRETRAINED_DIR}")
    options: dict[str, dict[str, Any]] = {}
    for table, allowed in (("ppo", PPO_OPTIONS), ("task", TASK_OPTIONS)):
        merged = {**shared[table], **check.keys(family.get(table, {}), f"{where}.{table}", list(allowed))}
        options[table] = {
            k: check.axis(v, f"{where}.{table}.{k}" if k in family.get(table, {}) else f"{table}.{k}", allowed[k],
                          search)
            for k, v in merged.items()
        }  # fmt: skip
    grid = {f"{t}.{k}": v for t, table in options.items() for k, v in table.items() if isinstance(v, list)}
    random = {f"{t}.{k}": v for t, table in options.items() for k, v in table.items() if isinstance(v, dict)}
    varying = [k for k, v in grid.items() if len(v) > 1] + list(random)
    rng = np.random.default_rng([sweep["seed"], index])
    trials = []
    for model, landmark_counts, seed, combo in itertools.product(
        models, counts, seeds, itertools.product(*grid.values())
    ):
        for _ in range(sweep["samples"] if search == "random" else 1):
            chosen = dict(zip(grid, combo, strict=True)) | {k: _draw(d, rng) for k, d in random.items()}
            tag = ",".join(f"{k.split('.', 1)[1]}={_value_text(chosen[k])}" for k in varying)
            label = "-".join(map(str, landmark_counts))
            parts = (
                [name] + ([model] if len(models) > 1 else []) + [f"n{label}", f"seed{seed}"] + ([tag] if tag else [])
            )
            trials.append(
                Trial(
                    "/".join(parts),
                    name,
                    model,
                    landmark_counts,
                    seed,
                    steps,
                    {k.split(".", 1)[1]: v for k, v in chosen.items() if k.startswith("ppo.")},
                    {k.split(".", 1)[1]: v for k, v in chosen.items() if k.startswith("task.")},
                    init_from,
                )
            )
    return trials


def parse_sweep(data: dict[str, Any], path: str | Path = "<sweep>") -> Sweep:
    """Check a decoded sweep file and expand its trials (see the module docstring for the format).

    Every trial's settings are checked as its training would check them, so a sweep that
    parses starts every trial.

    Raises:
        SweepError: One line naming the file and the first bad key: an unknown key, a
            wrong type, an empty grid, a value out of range, a duplicate trial.

    """
    check = _Checker(Path(path))
    check.keys(data, "file", TOP_KEYS)
    if "sweep" not in data:
        raise check.fail("file", "missing table [sweep]")
    head = check.keys(data["sweep"], "sweep", list(SWEEP_KEYS))
    for key in ("name", "steps"):
        if key not in head:
            raise check.fail("sweep", f"missing key {key!r}")
    for key, value in head.items():
        check.scalar(value, f"sweep.{key}", SWEEP_KEYS[key])
    sweep = {"search": "grid", "samples": 1, "seed": 0, "max_failures": 2, "cpus_per_trial": None} | head
    sweep.setdefault("target_reward", None)
    if sweep["target_reward"] is not None and not math.isfinite(sweep["target_reward"]):
        raise check.fail("sweep.target_reward", f"must be a finite number, got {sweep['target_reward']}")
    if sweep["search"] not in SEARCHES:
        raise check.fail("sweep.search", f"must be one of {', '.join(SEARCHES)}, got {sweep['search']!r}")
    for key, low in (("steps", 1), ("samples", 1), ("seed", 0), ("max_failures", 0), ("cpus_per_trial", 1)):
        if sweep[key] is not None and sweep[key] < low:
            raise check.fail(f"sweep.{key}", f"must be an integer >= {low}, got {sweep[key]}")
    if "samples" in head and sweep["search"] != "random":
        raise check.fail("sweep.samples", 'only a random search draws samples (search = "random")')
    shared = {
        "ppo": check.keys(data.get("ppo", {}), "ppo", list(PPO_OPTIONS)),
        "task": check.keys(data.get("task", {}), "task", list(TASK_OPTIONS)),
    }
    families = data.get("family")
    if not isinstance(families, list) or not families:
        raise check.fail("family", "needs at least one [[family]] table")
    trials = [t for i, f in enumerate(families) for t in _family_trials(check, f, i, shared, sweep)]
    seen: set[str] = set()
    for trial in trials:
        if trial.name in seen:
            raise check.fail("family", f"two trials share the folder {trial.name} (give the families distinct names)")
        seen.add(trial.name)
        shape = trial.task.get("fov_shape")
        if shape is not None and shape not in FOV_SHAPES:
            raise check.fail("task.fov_shape", f"must be one of {', '.join(FOV_SHAPES)}, got {shape!r}")
        for key, allowed in (("count_sampling", COUNT_SAMPLINGS), ("advantage_norm", ADVANTAGE_NORMS)):
            value = trial.task.get(key)
            if value is not None and value not in allowed:
                raise check.fail(f"task.{key}", f"must be one of {', '.join(allowed)}, got {value!r}")
        try:
            trial.run("runs")
        except ValueError as exc:
            raise check.fail(trial.name, str(exc).splitlines()[0]) from None
    return Sweep(
        sweep["name"],
        Path(path),
        sweep["steps"],
        sweep["search"],
        sweep["samples"],
        sweep["seed"],
        sweep["max_failures"],
        sweep["cpus_per_trial"],
        tuple(trials),
        None if sweep["target_reward"] is None else float(sweep["target_reward"]),
    )


def load_sweep(path: str | Path) -> Sweep:
    """Read, check and expand the sweep file ``path``.

    Raises:
        SweepError: If it cannot be read, is not TOML, or fails :func:`parse_sweep`'s checks.

    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SweepError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: not a TOML file ({str(exc).splitlines()[0]})") from None
    return parse_sweep(data, path)


# -- results -------------------------------------------------------------------------------
def trial_state(trial: Trial, root: str | Path) -> dict[str, Any] | None:
    """The training state of a trial's checkpoint in ``root``, or None before its first checkpoint."""
    checkpoint = Path(root) / trial.name / "checkpoint.zip"
    if not checkpoint.is_file():
        return None
    try:
        return read_checkpoint_state(checkpoint)
    except ValueError:
        return None


def results_rows(sweep: Sweep, root: str | Path) -> list[dict[str, Any]]:
    """One row per trial, from its run folder: status, steps, best and final validation, wall time.

    With a ``target_reward``, ``target_steps`` is the step of the trial's first
    validation at or above it (None: not reached yet).

    ``status`` is ``complete`` (manifest written), ``partial`` (checkpointed) or ``pending``.
    """
    rows = []
    for trial in sweep.trials:
        out = Path(root) / trial.name
        state = trial_state(trial, root)
        evaluations = state["evaluations"] if state else []
        manifest = out / "manifest.json"
        status = "complete" if manifest.is_file() else "partial" if state else "pending"
        final = evaluations[-1] if evaluations else {}
        row = {
            "trial": trial.name,
            "family": trial.family,
            "model": trial.model,
            "landmarks": list(trial.landmarks),
            "seed": trial.seed,
            "ppo": trial.ppo,
            "task": trial.task,
            "status": status,
            "steps": state["steps"] if state else 0,
            "best_reward": None if not state or state.get("best_reward") is None else round(state["best_reward"], 4),
            "best_steps": state.get("best_steps") if state else None,
            "final_reward": round(final["reward_mean"], 4) if final else None,
            "final_mae": round(final["mae"], 4) if final else None,
            "wall_s": round(state["wall_s"], 1) if state else None,
            "curve": [[e["steps"], round(e["reward_mean"], 4)] for e in evaluations],
        }
        if sweep.target_reward is not None:
            row["target_steps"] = next(
                (e["steps"] for e in evaluations if e["reward_mean"] >= sweep.target_reward), None
            )
        if status == "complete":
            row["command"] = read_json_file(manifest, "manifest").get("command", "")
        rows.append(row)
    return rows


def results_markdown(sweep: Sweep, rows: Sequence[dict[str, Any]]) -> str:
    """The sweep's results table: a line per trial, best first within each family."""

    def best(r: dict[str, Any]) -> str | None:
        return None if r["best_reward"] is None else f"{r['best_reward']:.2f} ({r['best_steps']})"

    columns = [
        Column("trial", "trial"),
        Column("status", "status"),
        Column("steps", "steps"),
        Column("best validation reward (at step)", best),
        Column("final reward", "final_reward", ".2f"),
        Column("final MAE", "final_mae", ".3f"),
        Column("wall s", "wall_s", ".0f"),
    ]
    if sweep.target_reward is not None:
        columns.append(Column(f"steps to {sweep.target_reward:g}", "target_steps", "d"))
    order = {f: i for i, f in enumerate(dict.fromkeys(r["family"] for r in rows))}
    ranked = sorted(rows, key=lambda r: (order[r["family"]], -(r["best_reward"] if r["best_reward"] is not None
                                                                else -math.inf)))  # fmt: skip
    return f"# Sweep {sweep.name} ({len(rows)} trials, {sweep.steps} steps each)\n\n" + markdown_table(columns, ranked)


def save_curves(path: str | Path, sweep: Sweep, rows: Sequence[dict[str, Any]]) -> None:
    """Validation reward over training steps, a panel per family and a line per trial (PNG, atomic)."""
    import matplotlib.pyplot as plt

    families = list(dict.fromkeys(r["family"] for r in rows))
    fig, axes = plt.subplots(1, len(families), figsize=(5 * len(families), 3.8), squeeze=False)
    for ax, family in zip(axes[0], families, strict=True):
        for r in (r for r in rows if r["family"] == family):
            if r["curve"]:
                steps, rewards = zip(*r["curve"], strict=True)
                ax.plot(steps, rewards, marker=".", label=r["trial"].removeprefix(family + "/"))
        ax.set(title=family, xlabel="environment steps", ylabel="validation reward (nats)")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=6)
    fig.suptitle(f"sweep {sweep.name}: validation curves")
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
