"""File input and output, in one place: atomic writes, staged output folders, JSON reading.

Every file the project writes (results, tables, manifests, training state, models,
figures) goes through :func:`atomic_write`: a temporary sibling is written, flushed
and renamed over the target, so a reader sees the old file or the new one, never a
partial one. Temporary files are created with mode 0666 filtered by the process
umask (like any ``open(..., "w")``), not ``mkstemp``'s 0600, and are removed when a
write fails.

An output folder that a command fills with several files is built by
:func:`staged_dir` in a hidden sibling and renamed into place at the end, so a
folder never mixes the files of two runs.

One writer per folder: :func:`folder_lock` takes an advisory lock (``flock``) that a
second process trying the same folder finds held, and is refused at once
(:class:`FolderBusy`, naming the holder's pid); the kernel drops the lock when its
process dies, however it dies, so a killed run's lock is taken over by the next. A
folder updated in place (a training run, a sweep) holds its lock file :data:`LOCK_FILE`
inside; a staged output folder, which is replaced as a whole, has it beside
(:func:`output_lock`), so the lock never moves with the folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import secrets
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

TMP_PREFIX = ".tmp-"
"""Prefix of every temporary file or folder this module creates (hidden, and easy to find)."""

OUTPUT_MARKER = ".active-perception-output"
"""File that :func:`staged_dir` puts in every folder it builds: only such a folder (or an
empty one) may be replaced by a later run, so pointing ``--out`` at a folder of other
files never deletes them."""


LOCK_FILE = ".active-perception-lock"
"""Lock file inside a folder written in place (a run folder, a sweep folder); it holds the
writer's pid and is removed when the writer lets go."""

OUTPUT_LOCK_PREFIX = ".lock-"
"""Prefix of the lock file beside a staged output folder (``.lock-<folder name>``)."""

LOCK_PID_WAIT_S = 1.0
"""Seconds to wait for a lock's new holder to write its pid before the error says "pid unknown"."""

LOCK_PID_POLL_S = 0.05
"""Seconds between reads of a lock file's pid while waiting for it."""

_held_locks: dict[str, int] = {}
"""Lock files this process holds (resolved path -> depth), so a nested lock of the same folder is a no-op."""


class FolderBusy(ValueError):
    """Another live process is writing the folder (it holds the folder's lock).

    Attributes:
        folder: The folder.
        pid: The holder's process id (None if it could not be read).

    """

    def __init__(self, folder: Path, pid: int | None, what: str = "folder") -> None:
        self.folder = folder
        self.pid = pid
        holder = f"process {pid}" if pid is not None else "another process (pid unknown)"
        super().__init__(
            f"{what} {folder} is in use by {holder}; wait for it to finish, stop it, or give another folder"
        )


def _lock_holder(fd: int) -> int | None:
    deadline = time.monotonic() + LOCK_PID_WAIT_S
    while True:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
        if text.isdigit():
            return int(text)
        if time.monotonic() >= deadline:
            return None
        time.sleep(LOCK_PID_POLL_S)


@contextlib.contextmanager
def folder_lock(lock: str | Path, folder: str | Path | None = None, what: str = "folder") -> Iterator[Path]:
    """Hold the advisory lock file ``lock`` for the block: the one writer of ``folder``.

    The lock is ``flock`` on ``lock`` (created if needed, this process's pid written
    into it, removed at the end). A lock file left by a process that died is taken
    over. Taking a lock this process already holds is a no-op (nested blocks).

    Args:
        lock: The lock file (its folder must exist).
        folder: The folder it guards, for the error (default: ``lock``'s folder).
        what: What the folder is, for the error ("run folder", "sweep folder").

    Raises:
        FolderBusy: If a live process holds it (the message names its pid).

    """
    lock = Path(lock)
    key = str(lock.absolute())
    if key in _held_locks:
        _held_locks[key] += 1
        try:
            yield lock
        finally:
            _held_locks[key] -= 1
        return
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _lock_holder(fd)
            os.close(fd)
            raise FolderBusy(Path(folder) if folder is not None else lock.parent, pid, what) from None
        # The last holder removes the file as it lets go: a lock on a removed file guards nothing.
        try:
            current = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            break
        os.close(fd)
    _held_locks[key] = 1
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield lock
    finally:
        del _held_locks[key]
        # Removed before it is unlocked, so no one locks a file that is about to go.
        lock.unlink(missing_ok=True)
        os.close(fd)


def output_lock(final: str | Path) -> Path:
    """The lock file of the staged output folder ``final``: beside it, as the folder is replaced whole."""
    final = Path(final)
    return final.with_name(f"{OUTPUT_LOCK_PREFIX}{final.name}")


TEMP_TOKEN_BYTES = 4
"""Random bytes in a temporary name (written as hex)."""


def temp_sibling(path: str | Path, suffix: str = "") -> Path:
    """A fresh hidden name beside ``path`` (not created)."""
    path = Path(path)
    return path.with_name(f"{TMP_PREFIX}{path.name}.{secrets.token_hex(TEMP_TOKEN_BYTES)}{suffix}")


def _open_new(path: Path) -> int:
    # O_EXCL: never clobber someone else's file; 0o666 lets the umask decide the mode.
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)


def atomic_write(path: str | Path, writer: Callable[[Path], None], suffix: str = "") -> None:
    """Write ``path`` atomically: ``writer(tmp)`` fills a temporary sibling, then a rename.

    Args:
        path: The file to write.
        writer: Called with the temporary path (already created, empty); it writes the
            content there. ``suffix`` lets libraries that pick a format from the file
            name (``.zip``, ``.png``) see the right one.
        suffix: Extension of the temporary file.

    """
    path = Path(path)
    tmp = temp_sibling(path, suffix or path.suffix)
    try:
        os.close(_open_new(tmp))
        writer(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented JSON atomically (a trailing newline, stable key order as given)."""
    atomic_write_text(path, json.dumps(data, indent=2) + "\n")


def save_figure(fig: Any, path: str | Path, **savefig_kwargs: Any) -> None:
    """Save a matplotlib figure atomically."""
    atomic_write(path, lambda tmp: fig.savefig(tmp, **savefig_kwargs))


def save_model(model: Any, path: str | Path) -> None:
    """Save an SB3 model (anything with ``save(path)``) atomically as a ``.zip``."""
    atomic_write(path, lambda tmp: model.save(tmp), suffix=".zip")


def remove_temporaries(folder: str | Path) -> list[Path]:
    """Delete the temporary files and folders this module left in ``folder`` (after a kill).

    Returns:
        The paths removed.

    """
    removed = []
    for p in Path(folder).glob(f"{TMP_PREFIX}*"):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def remove_stale_stages(final: str | Path) -> list[Path]:
    """Delete what killed runs of :func:`staged_dir` left beside ``final`` (staging and old folders).

    Only for the holder of ``final``'s :func:`output_lock`: no one else builds that folder.

    Returns:
        The paths removed.

    """
    final = Path(final)
    pattern = re.compile(rf"{re.escape(TMP_PREFIX + final.name)}\.[0-9a-f]{{{2 * TEMP_TOKEN_BYTES}}}(\.old)?")
    removed = []
    if final.parent.is_dir():
        for p in final.parent.iterdir():
            if pattern.fullmatch(p.name):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
                removed.append(p)
    return removed


def ensure_writable_dir(path: str | Path) -> Path:
    """Create ``path`` if needed and check it can be written, before any work starts.

    Raises:
        ValueError: If ``path`` is a file, or the folder cannot be created or written.

    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"output folder {path} is a file; give a folder path")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = temp_sibling(path / "write-check")
        os.close(_open_new(probe))
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"output folder {path} cannot be written: {exc.strerror or exc}") from None
    return path


def check_output_location(path: str | Path) -> Path:
    """Check that the folder ``path`` could be created or replaced, without creating it.

    A folder that exists may be replaced only if it is empty or was written by
    :func:`staged_dir` (it holds :data:`OUTPUT_MARKER`).

    Raises:
        ValueError: If ``path`` is a file, holds files of something else, or its parent
            cannot be written.

    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"output folder {path} is a file; give a folder path")
    if path.is_dir() and any(path.iterdir()) and not (path / OUTPUT_MARKER).is_file():
        raise ValueError(
            f"output folder {path} already holds files that no earlier run of this project wrote; "
            "give a new or empty folder (it is replaced as a whole)"
        )
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"output folder {path} cannot be created: {parent} is not writable")
    return path


@contextlib.contextmanager
def staged_dir(final: str | Path) -> Iterator[Path]:
    """Build an output folder in a hidden sibling and move it into place when the block ends.

    On success ``final`` is replaced as a whole (an older folder of the same name is
    removed after the new one is in place); on any error the staging folder is removed
    and ``final`` is left as it was. So a reader of ``final`` never sees a mix of two runs.
    A folder that holds anything other than an earlier output is never replaced.
    The block is the one writer of ``final``: it holds :func:`output_lock` (a no-op
    where the caller holds it already) and removes what killed runs left beside it.

    Raises:
        ValueError: See :func:`check_output_location`.
        FolderBusy: If another process is writing ``final``.

    """
    final = Path(final)
    check_output_location(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    with folder_lock(output_lock(final), final, "output folder"):
        remove_stale_stages(final)
        yield from _staged(final)


def _staged(final: Path) -> Iterator[Path]:
    stage = temp_sibling(final)
    stage.mkdir()
    try:
        (stage / OUTPUT_MARKER).write_text("written by active-perception; replaced as a whole by the next run\n")
        yield stage
        old = temp_sibling(final, ".old") if final.exists() else None
        if old is not None:
            os.replace(final, old)
        try:
            os.replace(stage, final)
        except BaseException:
            if old is not None:
                os.replace(old, final)
            raise
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def read_json_file(path: str | Path, what: str) -> Any:
    """Decode the JSON file ``path``; ``what`` names it in the errors ("episode file").

    Raises:
        ValueError: If the file is missing, not UTF-8 or not valid JSON; the message
            names the file.

    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} {path} does not exist")
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{what} {path} is not UTF-8 text (byte {exc.start}); save it as UTF-8 JSON") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} {path} is not valid JSON: {exc}") from None
