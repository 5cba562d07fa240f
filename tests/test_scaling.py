"""Shard timing and the makespan of a split (the Ray-free half of scripts/benchmark_ray.py)."""

import time

from policies.experiments import evaluate
from policies.experiments.scaling import TimingBackend, makespan, timed_runs


def test_makespan_of_known_shards():
    assert makespan([4.0, 3.0, 2.0, 1.0], 1) == 10.0
    assert makespan([4.0, 3.0, 2.0, 1.0], 2) == 5.0  # 4+1 and 3+2
    assert makespan([9.0, 1.0, 1.0], 8) == 9.0  # the largest shard bounds any number of workers


def test_timing_backend_times_each_shard_and_keeps_order():
    backend = TimingBackend()
    with backend.executor(None) as run:
        assert run(lambda x: time.sleep(x) or 2 * x, [0.0, 0.05, 0.0]) == [0.0, 0.1, 0.0]
    assert len(backend.seconds) == 3 and backend.seconds[1] >= 0.05  # each shard's own time, in order
    assert backend.seconds[1] > 5 * max(backend.seconds[0], backend.seconds[2])


def test_timed_runs_compare_each_backend_with_the_serial_run(tmp_path):
    argv = ["--models", "ppo-att", "--landmarks", "3"]
    figures = timed_runs("evaluate", evaluate.main, argv, tmp_path / "out", {1: TimingBackend()})
    assert figures["identical_results"] is True and figures["workers1_s"] > 0
    assert figures["shards"] == 3  # one per seed model
    assert figures["shard_s_max"] <= figures["shard_s_total"]
    assert 1.0 <= figures["ideal_speedup_2"] <= 2.0 + 1e-9 and figures["ideal_speedup_2"] <= figures["ideal_speedup_8"]
    assert "speedup_2_vs_1" not in figures  # needs both a 1- and a 2-worker run
