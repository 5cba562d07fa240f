"""Ray glue of the commands: a local or remote cluster, shards as Ray tasks, and Tune for sweeps.

The experiments in ``policies.experiments`` split their work into self-contained shards
and take an executor (``map(fn, shards)``); :class:`RayBackend` gives the evaluation
commands ``--workers`` and ``--address`` and maps the shards over Ray tasks, and
:class:`TuneBackend` runs a sweep's trials on Ray Tune. The wheel ships this file as the
top-level module ``active_perception_ray`` and registers both classes as entry points
(``active_perception.backends`` and ``active_perception.trial_runners``, name ``ray``),
where every command looks for its backend
(:func:`policies.experiments.cli.installed_backend`). Nothing under ``sim/``,
``perception/`` or ``policies/`` imports Ray, and importing this module does not either:
Ray is the optional extra ``distributed``, imported when a command's flags ask for it
(without it, one line naming ``pip install 'active-perception[distributed]'``).

Worker processes are started by the raylet (spawned, never forked from the driver),
so a driver that has imported MuJoCo or torch hands nothing inherited to them, and each
MuJoCo worker creates its own EGL context.

A local cluster is the driver's own: started without the dashboard, and a reaper
process (:mod:`policies.experiments.reaper`) kills what is left of it when the driver
ends, however it ends, so a SIGKILLed sweep leaves no Ray process behind. An
``--address`` is checked with a TCP connection first, and the whole connection has a
deadline (:data:`CONNECT_DEADLINE_S`): a port where no Ray head answers is one line
and exit 2, never Ray's endless retries.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any, TypeVar

from policies.experiments import cli, reaper

T = TypeVar("T")
R = TypeVar("R")

OBJECT_STORE_BYTES = 200 * 1024**2
"""Object store of a local cluster: shards and their results are small (episode layouts, trajectories)."""

PROBE_TIMEOUT_S = 5.0
"""Seconds to wait for a TCP connection to ``--address`` before calling it unreachable."""

CONNECT_DEADLINE_S = 25.0
"""Seconds ``ray.init`` may take to join an ``--address`` before the command gives up (exit 2)."""

CLIENT_PREFIX = "ray://"
"""Scheme of a Ray Client address (``ray://host:port``)."""

INSTALL_HINT = f"Ray is not installed: {cli.DISTRIBUTED_EXTRA} (in a checkout: make setup)"


def import_ray() -> Any:
    """Import Ray, or raise a one-line :class:`~policies.experiments.cli.BackendError` naming the extra."""
    try:
        import ray
    except ImportError:
        raise cli.BackendError(INSTALL_HINT) from None
    return ray


def worker_env() -> dict[str, str]:
    """Environment the workers need whatever node they run on: the headless GL backend."""
    return {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "RAY_DEDUP_LOGS": "0"}


def probe(address: str) -> None:
    """Check that something listens at ``address`` (``host:port`` or ``ray://host:port``) before Ray retries it.

    ``auto`` and addresses without a port are left to Ray (and :data:`CONNECT_DEADLINE_S`).

    Raises:
        BackendError: One line naming ``--address`` if the connection fails.

    """
    host, sep, port = address.removeprefix(CLIENT_PREFIX).rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=PROBE_TIMEOUT_S):
            pass
    except OSError as exc:
        raise cli.BackendError(
            f"no Ray cluster answers at --address {address} ({exc.strerror or exc}); "
            "start one (ray start --head) or leave --address out for a local cluster"
        ) from None


@contextmanager
def deadline(seconds: float, message: str) -> Iterator[None]:
    """Exit the process with ``message`` (one line, exit 2) if the block runs longer than ``seconds``.

    For calls that cannot be interrupted from Python (``ray.init``'s retries in C++);
    nothing is written at that point, so there is nothing to clean up but the lock
    files, which the next run takes over.
    """

    def expire() -> None:
        print(f"error: {message}", file=sys.stderr, flush=True)
        os._exit(2)

    timer = threading.Timer(seconds, expire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


_reapers: list[Any] = []
"""The reaper of this process's local cluster (its stdin is the pipe that keeps it waiting)."""


def stop_reaper() -> None:
    """Let the reaper of the local cluster go: it kills what ``ray.shutdown`` left and exits."""
    while _reapers:
        proc = _reapers.pop()
        proc.stdin.close()
        proc.wait()


def shutdown(ray: Any) -> None:
    """``ray.shutdown()``, then the reaper of a local cluster."""
    try:
        ray.shutdown()
    finally:
        stop_reaper()


def init(address: str | None = None, num_cpus: int | None = None) -> Any:
    """Connect to the cluster at ``address``, or start a local one of ``num_cpus`` (default: the machine's cores).

    Returns:
        The ``ray`` module, initialized.

    Raises:
        BackendError: If Ray is missing or the cluster cannot be reached.

    """
    ray = import_ray()
    if ray.is_initialized():
        return ray
    options: dict[str, Any] = {"runtime_env": {"env_vars": worker_env()}, "log_to_driver": True}
    if address is None:
        options |= {
            "num_cpus": num_cpus or os.cpu_count() or 1,
            "include_dashboard": False,
            "object_store_memory": OBJECT_STORE_BYTES,
        }
    if address is not None:
        probe(address)
    try:
        late = f"no Ray cluster joined at --address {address} within {CONNECT_DEADLINE_S:g} s"
        with deadline(CONNECT_DEADLINE_S, late) if address is not None else nullcontext():
            # "local": a new cluster even where `ray start` left one running (None would join it).
            ray.init(address=address or "local", **options)
    except Exception as exc:  # ConnectionError, RuntimeError, ValueError: all one line for the user
        text = str(exc).strip().splitlines()
        raise cli.BackendError(
            f"cannot start Ray at {address or 'a local cluster'}: {text[0] if text else exc}"
        ) from None
    try:
        check_spawned(ray)
        if address is None and sys.platform.startswith("linux"):
            # After the probe task: by then the raylet has started its agents too.
            _reapers.append(reaper.start(reaper.descendants(os.getpid())))
    except BaseException:
        shutdown(ray)
        raise
    return ray


def worker_ancestry() -> tuple[int, int]:
    """``(pid, parent pid)`` of the process this runs in (a probe task)."""
    return os.getpid(), os.getppid()


def check_spawned(ray: Any) -> None:
    """Check that Ray's workers are not forked from this process (a fork after a GL context deadlocks).

    Raises:
        BackendError: If a probe task runs in this process or in a child forked from it.

    """
    pid, parent = ray.get(ray.remote(num_cpus=0)(worker_ancestry).remote())
    if os.getpid() in (pid, parent):
        raise cli.BackendError("Ray runs tasks in this process or in processes forked from it; start a cluster")


def ray_map(fn: Callable[[T], R], items: Sequence[T], workers: int | None) -> list[R]:
    """``[fn(item) for item in items]`` as Ray tasks of one CPU, at most ``workers`` at once, in item order."""
    ray = import_ray()
    task = ray.remote(num_cpus=1, max_retries=2)(fn)
    limit = workers or len(items) or 1
    refs: list[Any] = []
    pending: list[Any] = []
    for item in items:
        if len(pending) >= limit:
            _, pending = ray.wait(pending, num_returns=1)
        ref = task.remote(item)
        refs.append(ref)
        pending.append(ref)
    return ray.get(refs)


class RayBackend:
    """``--workers N`` / ``--address ADDR``: the shards of an evaluation command as Ray tasks.

    Without either flag the command runs serially in its own process, as without Ray.
    """

    flags = cli.DISTRIBUTED_FLAGS

    def add_flags(self, parser: argparse.ArgumentParser) -> None:
        cli.add_distributed_flags(
            parser,
            "distributed (Ray)",
            workers_help="run the shards as Ray tasks, at most N at once (default: serially in this process)",
            address_help="Ray cluster to run on (e.g. auto or ray://head:10001; every node needs the project "
            "installed); default with --workers: a local cluster of this machine's cores",
        )

    @contextmanager
    def executor(self, args: argparse.Namespace) -> Iterator[cli.Executor]:
        if args.workers is None and args.address is None:
            yield cli.serial_map
            return
        ray = init(args.address)
        try:
            yield lambda fn, items: ray_map(fn, items, args.workers)
        finally:
            shutdown(ray)


# -- sweeps on Ray Tune ----------------------------------------------------------------------
def tune_trial(config: dict[str, Any], trials: dict[str, Any], runs: str) -> None:
    """Tune's function trainable: one trial of the sweep, its validations reported to Tune."""
    from ray import tune

    from policies.experiments.sweep import train_trial

    reported: list[int] = []

    def report(steps: int, score: dict[str, Any]) -> None:
        reported.append(steps)
        tune.report({"steps": steps, "reward_mean": score["reward_mean"], "mae": score.get("mae", float("nan"))})

    manifest = train_trial(trials[config["trial"]], Path(runs), report)
    if not reported:  # a trial that was already complete still reports its result once
        final = manifest["final_validation"]
        tune.report({"steps": manifest["steps"], "reward_mean": final["reward_mean"], "mae": final["mae"]})


class TuneBackend:
    """A sweep's trials on Ray Tune: a grid of the expanded trials, restorable and retried.

    Tune's experiment lives in ``OUT/tune-<hash of the trials>``: rerunning the same
    command restores it (``Tuner.restore``, errored trials resumed) and a failed or
    killed trial is retried up to the file's ``max_failures`` (``FailureConfig``); every
    (re)start of a trial resumes the training from the checkpoint in its run folder.
    """

    flags = cli.DISTRIBUTED_FLAGS

    def add_flags(self, parser: argparse.ArgumentParser) -> None:
        cli.add_distributed_flags(
            parser,
            "distributed (Ray Tune)",
            workers_help="run the trials on Ray Tune, at most N at once (default: one after the other in this "
            "process; with --address alone, as many as the cluster's CPUs allow, cpus_per_trial each)",
            address_help="Ray cluster to run on (every node needs the project installed and RUNS on shared "
            "storage); default: a local cluster of this machine's cores",
        )

    def run(self, sweep: Any, trials: Sequence[Any], runs: Path, out: Path, args: argparse.Namespace) -> None:
        from policies.experiments.sweep import TrialsFailed, experiment_name

        ray = init(args.address)
        try:
            from ray import tune

            cpus = {t.name: sweep.trial_cpus(t) for t in trials}
            trainable = tune.with_resources(
                tune.with_parameters(tune_trial, trials={t.name: t for t in trials}, runs=str(runs)),
                resources=lambda config: {"cpu": cpus[config["trial"]]},
            )
            path = out / experiment_name(trials)
            if tune.Tuner.can_restore(str(path)):
                print(f"restoring the sweep's Tune experiment {path}", flush=True)
                tuner = tune.Tuner.restore(str(path), trainable=trainable, resume_errored=True)
            else:
                tuner = tune.Tuner(
                    trainable,
                    param_space={"trial": tune.grid_search([t.name for t in trials])},
                    tune_config=tune.TuneConfig(
                        metric="reward_mean", mode="max", max_concurrent_trials=args.workers, reuse_actors=False
                    ),
                    run_config=tune.RunConfig(
                        name=path.name,
                        storage_path=str(out),
                        failure_config=tune.FailureConfig(max_failures=sweep.max_failures),
                        verbose=1,
                    ),
                )
            grid = tuner.fit()
            failed = [
                f"{r.config.get('trial', '?') if r.config else '?'} ({str(r.error).strip().splitlines()[-1]})"
                for r in grid
                if r.error
            ]
            if failed:
                raise TrialsFailed(f"{len(failed)} trial(s) failed: {'; '.join(failed)}")
        finally:
            shutdown(ray)
