"""Time to quality: the crossing of a validation history, the measurement on tiny budgets, the
benchmark's JSON key, the sweep file's target, and the committed models' pinned settings."""

import json
from dataclasses import asdict, fields
from pathlib import Path

import pytest

from policies.experiments import benchmark
from policies.experiments.time_to_quality import (
    PAPER_REWARD,
    QualityTarget,
    Validation,
    _Recorder,
    _TargetReached,
    first_crossing,
    measure,
    run_sweep,
)
from policies.settings import PPOSettings
from policies.sweeps import SweepError, load_sweep, parse_sweep, results_markdown, results_rows

ROOT = Path(__file__).resolve().parent.parent
TINY = PPOSettings(n_envs=8, n_steps=32, batch_size=256, n_epochs=1, eval_every=512, eval_episodes=4, torch_threads=1)


def history(*rewards: float) -> list[Validation]:
    return [Validation(1000 * (i + 1), r, 2.0 * (i + 1), 3.0 * (i + 1), 2.5 * (i + 1)) for i, r in enumerate(rewards)]


def test_first_crossing_is_the_first_validation_at_or_above_the_target():
    h = history(10.0, 29.9, 30.27, 28.0, 31.5)
    assert first_crossing(h, 30.27) is h[2]  # equal counts, and the later, higher one does not
    assert first_crossing(h, 31.0) is h[4]
    assert first_crossing(h, 5.0) is h[0]
    assert first_crossing(h, 31.6) is None
    assert first_crossing([], 0.0) is None


def test_recorder_excludes_validation_time_and_stops_at_the_target():
    recorder = _Recorder(QualityTarget(reward=30.0))
    recorder.wall0 -= 10.0  # as if training had started 10 s ago
    recorder(2048, {"reward_mean": 20.0, "validation_s": 4.0, "validation_cpu_s": 0.5})
    first = recorder.history[0]
    assert first.steps == 2048 and first.wall_s == pytest.approx(10.0, abs=0.5)
    assert first.train_s == pytest.approx(first.wall_s - 4.0)
    with pytest.raises(_TargetReached):
        recorder(4096, {"reward_mean": 30.0, "validation_s": 1.0, "validation_cpu_s": 0.5})
    assert recorder.validation_s == 5.0 and recorder.history[1].train_s == pytest.approx(recorder.history[1].wall_s - 5)
    going_on = _Recorder(QualityTarget(reward=30.0, stop_at_target=False))
    going_on(2048, {"reward_mean": 35.0, "validation_s": 0.0, "validation_cpu_s": 0.0})  # no stop


def test_quality_target_checks_its_fields():
    with pytest.raises(ValueError, match="max_steps"):
        QualityTarget(max_steps=0)
    with pytest.raises(ValueError, match="reward"):
        QualityTarget(reward=float("nan"))
    assert QualityTarget().reward == PAPER_REWARD == 30.27


def test_measure_stops_at_a_reachable_target_and_reports_none_for_an_unreachable_one():
    reached = measure(TINY, QualityTarget(reward=-1e9, max_steps=4096))
    assert reached["reached"] and reached["steps_to_target"] == 512 == reached["trained_steps"]
    assert 0 < reached["time_to_target_s"] <= reached["time_to_target_wall_s"]
    assert reached["time_to_target_cpu_s"] > 0 and reached["settings"] == asdict(TINY)
    assert len(reached["curve"]) == 1  # stopped at the crossing

    missed = measure(TINY, QualityTarget(reward=1e9, max_steps=1024))
    assert not missed["reached"] and missed["time_to_target_s"] is None and missed["steps_to_target"] is None
    assert [c[0] for c in missed["curve"]] == [512, 1024] and missed["trained_steps"] == 1024
    assert missed["final_reward"] == missed["curve"][-1][1] or missed["final_reward"] == pytest.approx(
        missed["curve"][-1][1], abs=1e-4
    )


def _benchmark(tmp_path, *flags):
    out = tmp_path / "b.json"
    code = benchmark.main(
        [
            "--json",
            str(out),
            "--only-time-to-quality",
            "--ttq-max-steps",
            "2048",
            "--ttq-eval-every",
            "2048",
            "--ttq-threads",
            "1",
            *flags,
        ]
    )
    assert code == 0
    return json.loads(out.read_text())


def test_benchmark_reports_time_to_paper_reward(tmp_path):
    figures = _benchmark(tmp_path, "--ttq-target=-1e9")
    assert figures["time_to_paper_reward_steps"] == 2048 and figures["time_to_paper_reward_s"] > 0
    assert figures["time_to_paper_reward_cpu_s"] > 0
    assert figures["time_to_paper_reward"]["settings"] == asdict(PPOSettings(eval_every=2048, torch_threads=1))

    figures = _benchmark(tmp_path, "--ttq-target", "1e9", "--ttq-baseline")
    assert figures["time_to_paper_reward_s"] is None and figures["time_to_paper_reward_steps"] is None
    assert "time_to_paper_reward_committed_s" in figures and figures["time_to_paper_reward_committed_s"] is None
    committed = figures["time_to_paper_reward_committed"]["settings"]
    assert committed["n_epochs"] == 10 and committed["learning_rate"] == 2e-3


def test_benchmark_refuses_a_bad_time_to_quality_flag(tmp_path, capsys):
    assert benchmark.main(["--json", str(tmp_path / "b.json"), "--ttq-max-steps", "0"]) == 2
    assert "max_steps" in capsys.readouterr().err and not (tmp_path / "b.json").exists()


# -- the sweep file --------------------------------------------------------------------------
BASE = {
    "sweep": {"name": "t", "steps": 1024, "target_reward": -1e9},
    "ppo": {
        k: getattr(TINY, k)
        for k in ("n_envs", "n_steps", "batch_size", "n_epochs", "eval_every", "eval_episodes", "torch_threads")
    },
    "family": [{"name": "f", "model": "ppo-att", "landmarks": 3, "ppo": {"n_epochs": [1, 2]}}],
}


def test_sweep_target_reward_is_parsed_and_checked():
    sweep = parse_sweep(BASE)
    assert sweep.target_reward == -1e9 and len(sweep.trials) == 2
    assert parse_sweep({**BASE, "sweep": {"name": "t", "steps": 10}}).target_reward is None
    for bad, message in (("x", "sweep.target_reward: must be a number"), (float("inf"), "must be a finite number")):
        with pytest.raises(SweepError, match=message):
            parse_sweep({**BASE, "sweep": {"name": "t", "steps": 10, "target_reward": bad}})


def test_sweep_results_give_the_steps_to_the_target(tmp_path):
    sweep = parse_sweep({**BASE, "sweep": {**BASE["sweep"], "target_reward": 1e9}})
    rows = run_sweep(sweep, tmp_path / "ttq")
    assert [r["trial"] for r in rows] == [t.name for t in sweep.trials]
    assert all(r["steps_to_target"] is None and r["trained_steps"] == 1024 for r in rows)
    table = (tmp_path / "ttq" / "results.md").read_text()
    assert "f/n3/seed0/n_epochs=2" in table and "| — |" in table
    assert run_sweep(sweep, tmp_path / "ttq") == rows  # a rerun measures nothing again

    from policies.experiments.sweep import train_trial

    reached = parse_sweep(BASE)
    train_trial(reached.trials[0], tmp_path / "runs")
    row = results_rows(reached, tmp_path / "runs")[0]
    assert row["target_steps"] == 512 and "steps to -1e+09" in results_markdown(reached, [row])


def test_time_to_quality_sweep_file_spells_out_what_it_sweeps():
    sweep = load_sweep(ROOT / "scripts" / "sweeps" / "time_to_quality.toml")
    assert sweep.target_reward == PAPER_REWARD and sweep.steps == 1_000_000
    swept = {"n_envs", "n_steps", "batch_size", "n_epochs", "learning_rate", "lr_final_fraction", "torch_threads"}
    for trial in sweep.trials:
        assert trial.landmarks == (5,) and swept <= trial.ppo.keys(), trial.name
        assert trial.settings().eval_episodes == 100


CHOSEN = "b256-e3-lr3-decay"
"""The family of scripts/sweeps/time_to_quality.toml that the defaults follow (docs/SCALE_OUT.md)."""


def test_defaults_are_the_settings_the_time_to_quality_sweep_chose():
    sweep = load_sweep(ROOT / "scripts" / "sweeps" / "time_to_quality.toml")
    chosen = next(t for t in sweep.trials if t.family == CHOSEN).settings()
    defaults = PPOSettings()
    for key in ("n_envs", "n_steps", "batch_size", "n_epochs", "learning_rate", "lr_final_fraction"):
        assert getattr(defaults, key) == getattr(chosen, key), key
    committed = next(t for t in sweep.trials if t.family == "committed").settings()
    assert (committed.batch_size, committed.n_epochs, committed.learning_rate) == (1024, 10, 2e-3)


# -- the committed models' settings stay pinned --------------------------------------------------
def test_pretrained_sweep_pins_the_settings_of_the_committed_models():
    """Each committed family trains, from pretrained.toml, with the settings its manifests record.

    The manifests predate ``lr_final_fraction`` and ``log_std_init``; their absence means
    the values of that time (constant rate, log-std 0).
    """
    sweep = load_sweep(ROOT / "scripts" / "sweeps" / "pretrained.toml")
    then = {"lr_final_fraction": 1.0, "log_std_init": 0.0}
    names = {f.name for f in fields(PPOSettings)}
    checked = 0
    for trial in sweep.trials:
        manifest = ROOT / "policies" / "pretrained" / trial.name / "manifest.json"
        if not manifest.is_file():
            continue
        recorded = {**then, **json.loads(manifest.read_text())["settings"]}
        assert asdict(trial.settings()) == {k: recorded[k] for k in names}, trial.name
        command = trial.run("runs").command
        for key in ("n_epochs", "learning_rate", "n_envs", "batch_size"):
            assert f"--{key.replace('_', '-')} " in command, (trial.name, key)
        checked += 1
    assert checked >= 50


def test_time_to_quality_command_refuses_bad_input_before_writing(tmp_path, capsys):
    from policies.experiments.time_to_quality import main

    out = tmp_path / "out"
    assert main([str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert "cannot be read" in capsys.readouterr().err
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(
        '[sweep]\nname = "m"\nsteps = 100\n[[family]]\nname = "f"\nmodel = "ppo-att"\nlandmarks = [[3, 5]]\n'
    )
    assert main([str(mixed), "--out", str(out)]) == 2
    assert "one landmark count per trial" in capsys.readouterr().err
    assert main([str(ROOT / "scripts" / "sweeps" / "time_to_quality.toml"), "--families", "nope"]) == 2
    assert "no family 'nope'" in capsys.readouterr().err and not out.exists()
