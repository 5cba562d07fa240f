"""What the experiment commands share: flag types with ranges, one-line errors, staged output.

Every command parses its flags with :class:`Parser`, whose errors are ``ValueError`` s
(one line naming the flag and the allowed range), loads and checks every input, and
only then builds its output folder with :func:`write_staged` (in a hidden sibling,
renamed into place), so a bad flag or a broken input file leaves nothing behind and a
reader never sees a folder that mixes two runs. :func:`fail` reports such an error as
one line on stderr with exit code 2.

One command writes an output folder at a time: :func:`hold_output` takes the folder's
lock (:func:`sim.io.output_lock`, beside it) before any work starts, so a second
command on the same ``--out`` exits 2 at once naming the first one's pid, and removes
the staging folders a killed earlier run left there. Ctrl-C (SIGINT) and SIGTERM stop
a command with one line on stderr (exit 130 and 143), its staging folder removed and
the old output left as it was.

Experiments split their work into independent shards and hand them to an
:data:`Executor` (a ``map``): :func:`serial_map` runs them in this process, in order; a
:class:`Backend` adds its flags to a command and maps the shards over other processes or
machines. Both run the same shard function and the results are merged in shard order,
so the output does not depend on the executor. A command finds its backend through the
entry points of the installed distributions (:func:`installed_backend`, group
:data:`BACKENDS`): the project registers its Ray glue there (the top-level module
``active_perception_ray``, ``scripts/active_perception_ray.py`` in a checkout), so nothing here imports Ray and
an installed command has ``--workers`` whenever the glue is installed.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import math
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Protocol, TypeVar

from sim.io import FolderBusy, check_output_location, folder_lock, output_lock, remove_stale_stages, staged_dir

T = TypeVar("T")
R = TypeVar("R")

Executor = Callable[[Callable[[T], R], Sequence[T]], list[R]]
"""``map(fn, items) -> [fn(item) for item in items]``, in item order, wherever the calls run."""


def serial_map(fn: Callable[[T], R], items: Sequence[T]) -> list[R]:
    """The default :data:`Executor`: every call in this process, one after the other."""
    return [fn(item) for item in items]


class Backend(Protocol):
    """Where a command's shards run: its flags, and the executor those flags select.

    Attributes:
        flags: The backend's flags, each taking one value. They choose where the work
            runs, not what it computes, so recorded commands leave them out
            (:func:`recorded_argv`) and a results file does not depend on them.

    """

    flags: tuple[str, ...]

    def add_flags(self, parser: argparse.ArgumentParser) -> None:
        """Add the backend's flags (e.g. ``--workers``, ``--address``) to a command's parser."""

    def executor(self, args: argparse.Namespace) -> Any:
        """A context manager yielding the :data:`Executor` of the parsed flags.

        Raises:
            BackendError: If the executor cannot start (one line, reported as exit 2).

        """


BACKENDS = "active_perception.backends"
"""Entry-point group of the installed :class:`Backend` s (``[project.entry-points]`` in pyproject.toml)."""

TRIAL_RUNNERS = "active_perception.trial_runners"
"""Entry-point group of the installed sweep runners (:class:`policies.experiments.sweep.TrialRunner`)."""

DISTRIBUTED_EXTRA = "pip install 'active-perception[distributed]'"
"""How to install Ray for the backends (in a checkout: ``make setup``)."""


def installed_backend(group: str = BACKENDS) -> Any | None:
    """The backend an installed distribution registers in the entry-point group ``group``, built.

    The first entry by name where several are registered; loading one imports its module,
    never Ray itself (a backend imports Ray when its flags ask for it).

    Returns:
        The backend, or None where no distribution registers one (the commands then run
        serially, without the backend's flags).

    Raises:
        BackendError: If a registered backend cannot be loaded (a broken or stale install).

    """
    entries = sorted(importlib.metadata.entry_points(group=group), key=lambda entry: entry.name)
    if not entries:
        return None
    entry = entries[0]
    try:
        return entry.load()()
    except Exception as exc:  # ImportError, AttributeError, the constructor's own: one line for the user
        raise BackendError(
            f"the installed backend {entry.name!r} ({entry.value}) cannot be loaded: {exc}; reinstall the project"
        ) from None


def backend_or_installed(backend: Backend | None, group: str = BACKENDS) -> Any | None:
    """``backend``, or where it is None the installed one of ``group`` (:func:`installed_backend`)."""
    return installed_backend(group) if backend is None else backend


def flags_given(backend: Any | None, args: argparse.Namespace) -> bool:
    """Whether ``args`` holds a value for one of ``backend``'s flags (a backend runs only when asked to)."""
    if backend is None:
        return False
    return any(getattr(args, flag.removeprefix("--").replace("-", "_"), None) is not None for flag in backend.flags)


@contextmanager
def executor_of(backend: Backend | None, args: argparse.Namespace) -> Iterator[Executor]:
    """The executor of ``backend`` for ``args``, or :func:`serial_map` without a backend."""
    if backend is None:
        yield serial_map
    else:
        with backend.executor(args) as run:
            yield run


def parse_args(parser: argparse.ArgumentParser, argv: list[str] | None, backend: Backend | None) -> Any:
    """Parse ``argv`` with the command's flags and, given a backend, its flags too."""
    if backend is not None:
        backend.add_flags(parser)
    return parser.parse_args(argv)


def recorded_argv(argv: Sequence[str], backend: Backend | None) -> list[str]:
    """``argv`` without the backend's flags and their values (``--workers 2``, ``--workers=2``)."""
    flags = set(backend.flags) if backend is not None else set()
    kept: list[str] = []
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg in flags:
            skip = True
        elif arg.split("=", 1)[0] not in flags:
            kept.append(arg)
    return kept


DISTRIBUTED_FLAGS = ("--workers", "--address")
"""The flags a distributed backend adds (``active_perception_ray``); not recorded as commands' arguments."""


def add_distributed_flags(parser: argparse.ArgumentParser, title: str, workers_help: str, address_help: str) -> None:
    """Add ``--workers N`` and ``--address ADDR`` in a group ``title`` (the Ray backends' flags)."""
    group = parser.add_argument_group(title)
    group.add_argument("--workers", type=positive_int, default=None, help=workers_help)
    group.add_argument("--address", default=None, help=address_help)


class OutputError(ValueError):
    """The output folder cannot be built."""


class BackendError(ValueError):
    """The executor a backend's flags select cannot start (e.g. no cluster at ``--address``)."""


RUN_ERRORS = (OutputError, BackendError, FolderBusy)
"""Errors of a run that has passed its checks: reported as one line (exit 2), the old output left as it was."""

INTERRUPTED_EXIT = 128 + signal.SIGINT
"""Exit code of a command stopped by Ctrl-C (SIGINT), as a shell reports it."""

TERMINATED_EXIT = 128 + signal.SIGTERM
"""Exit code of a command stopped by SIGTERM."""


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that ``finally`` blocks and staged folders clean up.

    A ``BaseException`` like ``KeyboardInterrupt``: no ``except Exception`` swallows it.
    """


@contextmanager
def sigterm_raises() -> Iterator[None]:
    """While active, SIGTERM raises :class:`Terminated` in the main thread (elsewhere: no change)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise Terminated(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def interrupted(exc: BaseException) -> int:
    """Report a stop by SIGINT or SIGTERM as one line on stderr; returns the exit code (130 or 143)."""
    name, code = ("SIGTERM", TERMINATED_EXIT) if isinstance(exc, Terminated) else ("Ctrl-C", INTERRUPTED_EXIT)
    print(f"interrupted ({name}): stopped; the output folder is left as it was", file=sys.stderr)
    return code


def handle_interrupts(body: Callable[[], int]) -> int:
    """``body()``'s exit code, or :func:`interrupted`'s if SIGINT or SIGTERM stops it."""
    try:
        with sigterm_raises():
            return body()
    except (KeyboardInterrupt, Terminated) as exc:
        return interrupted(exc)


@contextmanager
def hold_output(out: str | Path) -> Iterator[Path]:
    """Be the one writer of the output folder ``out`` for the block (its lock, beside it).

    Creates ``out``'s parent if needed (the staged folder is built there) and removes
    what killed earlier runs left beside ``out`` (:func:`sim.io.remove_stale_stages`).

    Raises:
        FolderBusy: If another process is writing ``out`` (the message names its pid).
        OutputError: If the lock cannot be created.

    """
    out = Path(out)
    with ExitStack() as stack:
        try:
            out.absolute().parent.mkdir(parents=True, exist_ok=True)
            stack.enter_context(folder_lock(output_lock(out), out, "output folder"))
        except OSError as exc:
            raise OutputError(f"output folder {out} cannot be written: {exc.strerror or exc}") from None
        remove_stale_stages(out)
        yield out


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors raise ``ValueError`` instead of printing usage and exiting."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ValueError(message)


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def unit_fraction(text: str) -> float:
    """A number in (0, 1]."""
    value = _number(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1], got {text}")
    return value


def positive_int(text: str) -> int:
    """An integer > 0."""
    value = _integer(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def check_output(path: str | Path) -> Path:
    """Check, without creating anything, that the output folder ``path`` can be built.

    Raises:
        ValueError: If ``path`` or the nearest existing folder above it is a file, or that
            folder cannot be written.

    """
    path = Path(path)
    above = path.absolute().parent
    while not above.exists():
        above = above.parent
    if not above.is_dir():
        raise ValueError(f"output folder {path} cannot be written: {above} is a file")
    try:
        return check_output_location(path)
    except ValueError as exc:
        raise ValueError(str(exc).replace("cannot be created", "cannot be written")) from None


def write_staged(out: str | Path, fill: Callable[[Path], Any]) -> Any:
    """Build the folder ``out`` with ``fill(stage)`` in a hidden sibling, then rename it into place.

    Returns:
        What ``fill`` returns.

    Raises:
        OutputError: If the folder cannot be built (the old ``out``, if any, is left as it was).
        FolderBusy: If another process is writing ``out`` (see :func:`hold_output`).

    """
    with hold_output(out):
        try:
            with staged_dir(out) as stage:
                return fill(stage)
        except OSError as exc:
            raise OutputError(f"output folder {out} cannot be written: {exc.strerror or exc}") from None


def run_command(
    parser: argparse.ArgumentParser,
    argv: list[str] | None,
    backend: Backend | None,
    plan: Callable[[argparse.Namespace], Any],
    run: Callable[[Any, argparse.Namespace, Path, Executor], Any],
) -> tuple[int, argparse.Namespace | None, Any]:
    """The shape every experiment command shares: check everything, then fill a staged ``--out``.

    Flags, the output location and every input (``plan``) are checked before anything is
    written; then ``run(jobs, args, stage, executor)`` fills the staged folder.

    Returns:
        ``(exit code, args, what run returned)``: 0 on success, 2 with one line on stderr
        for a bad flag, input or output or an output folder another process is writing,
        130 / 143 with one line for SIGINT / SIGTERM (``args`` and the result are then None).

    """
    try:
        with sigterm_raises():
            try:
                args = parse_args(parser, argv, backend)
                check_output(args.out)
                jobs = plan(args)
            except ValueError as exc:
                return fail(exc), None, None
            try:
                with hold_output(args.out), executor_of(backend, args) as executor:
                    result = write_staged(args.out, lambda stage: run(jobs, args, stage, executor))
            except RUN_ERRORS as exc:
                return fail(exc), None, None
    except (KeyboardInterrupt, Terminated) as exc:
        return interrupted(exc), None, None
    return 0, args, result


def fail(exc: BaseException) -> int:
    """Report an input error as one line on stderr; returns the exit code 2."""
    print(f"error: {exc}", file=sys.stderr)
    return 2
