"""Kill what a driver started once the driver is gone, however it died (Linux ``/proc``).

A local Ray cluster's head processes die with the driver that started it, but its node
agents (``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``) outlive a SIGKILLed driver
by a minute or more, waiting on the dead cluster. The Ray glue (``active_perception_ray``) therefore
starts this module as a small separate process (:func:`start`) with the driver's
descendants at the time: it blocks on a pipe only the driver writes to, and at its end
(the driver exited or was killed) kills those of them still running. Standard library
only, so it starts in milliseconds.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

PROC = Path("/proc")
"""Where the kernel lists processes."""

START_TIME_FIELD = 19
"""Index of ``starttime`` among the fields of ``/proc/<pid>/stat`` after the command name."""

PARENT_FIELD = 1
"""Index of the parent pid among the fields of ``/proc/<pid>/stat`` after the command name."""


def _stat(pid: int) -> list[str] | None:
    try:
        text = (PROC / str(pid) / "stat").read_text()
    except OSError:
        return None
    # The command name is in parentheses and may itself hold spaces or parentheses.
    return text[text.rindex(")") + 2 :].split()


def start_time(pid: int) -> int | None:
    """When process ``pid`` started (clock ticks since boot), or None if it is gone; tells a reused pid apart."""
    fields = _stat(pid)
    return int(fields[START_TIME_FIELD]) if fields else None


def descendants(root: int) -> list[tuple[int, int]]:
    """``(pid, start time)`` of every living descendant of process ``root``."""
    children: dict[int, list[int]] = {}
    for entry in PROC.iterdir():
        if entry.name.isdigit():
            fields = _stat(int(entry.name))
            if fields:
                children.setdefault(int(fields[PARENT_FIELD]), []).append(int(entry.name))
    found, todo = [], list(children.get(root, []))
    while todo:
        pid = todo.pop()
        started = start_time(pid)
        if started is not None:
            found.append((pid, started))
            todo.extend(children.get(pid, []))
    return found


def reap(processes: list[tuple[int, int]]) -> list[int]:
    """SIGKILL each ``(pid, start time)`` still running as the same process; returns the pids killed."""
    killed = []
    for pid, started in processes:
        if start_time(pid) == started:
            try:
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            except ProcessLookupError:
                pass
    return killed


def start(processes: list[tuple[int, int]]) -> subprocess.Popen:
    """Start the reaper of ``processes``: it kills them when the returned process's stdin closes.

    The caller keeps the pipe open for as long as the processes should live; the kernel
    closes it when the caller dies. The reaper has its own session, so a Ctrl-C meant
    for the caller's terminal does not stop it first.
    """
    return subprocess.Popen(
        [sys.executable, "-I", __file__, *(f"{pid}:{started}" for pid, started in processes)],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def main(argv: list[str] | None = None) -> int:
    """Wait for the end of stdin, then kill the ``PID:START`` processes of the arguments."""
    args = sys.argv[1:] if argv is None else argv
    processes = [(int(pid), int(started)) for pid, started in (a.split(":") for a in args)]
    sys.stdin.buffer.read()
    reap(processes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
