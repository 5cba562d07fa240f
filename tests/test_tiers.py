"""The test tiers: markers by what a test needs, and the per-test time limit (tests/conftest.py)."""

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_a_test_past_its_time_limit_fails_and_the_next_one_runs(tmp_path):
    shutil.copy(ROOT / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_sleepy.py").write_text(
        textwrap.dedent("""
        import time

        import pytest


        @pytest.mark.time_limit(1)
        def test_sleeps_too_long():
            time.sleep(30)


        def test_after():
            assert True
        """)
    )
    markers = ["-o", "markers=time_limit mujoco training packaging slow", "-p", "no:cacheprovider"]
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", *markers, str(tmp_path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 1, res.stdout[-2000:]
    assert "ran past its time limit of 1 s" in res.stdout and "1 failed, 1 passed" in res.stdout


@pytest.mark.parametrize(
    ("marker", "test"),
    [
        ("training", "tests/test_training.py::test_short_training_beats_random"),
        ("training", "tests/test_joint_network.py::test_train_script_records_the_time_input"),
        ("mujoco", "tests/test_mujoco_env.py::test_benchmark_function"),
        ("packaging", "tests/test_packaging.py::test_every_script_is_a_command_of_the_same_main"),
    ],
)
@pytest.mark.slow  # subprocesses or many envs, several seconds: the fast tier keeps its time budget
def test_tests_carry_the_markers_of_what_they_need(marker, test):
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-m", marker, test],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert test in res.stdout, res.stdout[-2000:]


@pytest.mark.slow  # subprocesses or many envs, several seconds: the fast tier keeps its time budget
def test_training_and_wheel_builds_are_slow_and_the_rest_of_packaging_is_not():
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-m", "not slow", "tests/test_packaging.py",
         "tests/test_training.py"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    collected = [line for line in res.stdout.splitlines() if "::" in line]
    assert "tests/test_packaging.py::test_every_script_is_a_command_of_the_same_main" in collected
    names = {line.split("::")[1].split("[")[0] for line in collected}
    assert not names & {
        "test_short_training_beats_random",
        "test_resume_with_other_settings_is_refused_and_changes_nothing",
        "test_wheel_holds_every_package_the_assets_and_the_policies",
        "test_installed_commands_answer_help_from_a_scratch_venv",
    }
    assert {"test_every_script_is_a_command_of_the_same_main", "test_settings_reject_bad_values"} <= names
