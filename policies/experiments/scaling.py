"""How the experiments scale: per-shard timing, the makespan of a shard split, and 1-vs-2-worker runs.

Pure and executor-agnostic: the backends of the parallel runs come from the caller
(``scripts/benchmark_ray.py`` passes Ray ones), so nothing here imports Ray.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from policies.experiments import cli


def load() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(x, 2) for x in os.getloadavg()]


class TimingBackend:
    """Runs the shards serially in this process and records each one's wall time."""

    flags: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.seconds: list[float] = []

    def add_flags(self, parser: argparse.ArgumentParser) -> None:
        pass

    @contextmanager
    def executor(self, args: argparse.Namespace) -> Iterator[cli.Executor]:
        def run(fn: Callable, items: list) -> list:
            results = []
            for item in items:
                start = time.perf_counter()
                results.append(fn(item))
                self.seconds.append(time.perf_counter() - start)
            return results

        yield run


def makespan(seconds: list[float], workers: int) -> float:
    """Wall time of shards of these durations on ``workers`` idle workers, in submission order (greedy)."""
    free = [0.0] * workers
    for s in seconds:
        free[free.index(min(free))] += s
    return max(free)


def timed_runs(
    name: str, main: Callable[..., int], argv: list[str], out: Path, workers: Mapping[int, cli.Backend]
) -> dict[str, Any]:
    """``main(argv)`` serially, then on each backend of ``workers``; wall times, speedup, same results.

    ``workers`` maps a worker count to its backend (``{1: ..., 2: ...}`` gives
    ``speedup_2_vs_1``). The serial run times every shard, which gives the speedup 2
    and 8 idle workers would reach with this shard split (``ideal_speedup_*``: total
    over the makespan).
    """
    figures: dict[str, Any] = {}
    reference = None
    timing = TimingBackend()
    runs = [("serial_s", timing), *((f"workers{n}_s", backend) for n, backend in sorted(workers.items()))]
    for label, backend in runs:
        start = time.perf_counter()
        code = main([*argv, "--out", str(out)], backend=backend)
        figures[label] = round(time.perf_counter() - start, 2)
        if code != 0:
            raise SystemExit(f"{name} exited {code}")
        data = (out / "results.json").read_bytes()
        reference = reference or data
        figures.setdefault("identical_results", True)
        figures["identical_results"] &= data == reference
        print(f"{name}: {label} {figures[label]:.1f} s", flush=True)
    if {1, 2} <= workers.keys():
        figures["speedup_2_vs_1"] = round(figures["workers1_s"] / figures["workers2_s"], 3)
    total = sum(timing.seconds)
    figures |= {
        "shards": len(timing.seconds),
        "shard_s_total": round(total, 2),
        "shard_s_max": round(max(timing.seconds), 2),
        "ideal_speedup_2": round(total / makespan(timing.seconds, 2), 3),
        "ideal_speedup_8": round(total / makespan(timing.seconds, 8), 3),
    }
    return figures
