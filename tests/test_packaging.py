"""A wheel of the project works outside the checkout: packages, assets and pretrained policies."""

import ast
import os
import shutil
import site
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP = shutil.ignore_patterns(
    ".git", ".venv", "outputs", "build", "dist", "*.egg-info", "__pycache__", ".*_cache", "tests", "*.pyc"
)

STEP = textwrap.dedent("""
    import json, sys
    import numpy as np
    import sim, policies
    from sim.mujoco import assets
    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
    from policies.checkpoints import checkpoint_path
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=2)
    env.reset(seed=0, options={"landmarks": [[0.0, 0.0], [9.0, 9.0]], "agent": [0.0, 0.0]})
    _, _, _, _, info = env.step(np.zeros(2))
    env.close()
    print(json.dumps({
        "sim": sim.__file__,
        "policies": policies.__file__,
        "assets": str(assets.ASSETS_DIR),
        "scene": str(assets.ASSETS_DIR / assets.SCENE_FILE),
        "measured": info["measured"].tolist(),
        "checkpoint": str(checkpoint_path("ppo-att-square", 5, 0)),
    }))
""")


COMMANDS: dict[str, str] = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
"""The console commands the wheel installs, and their ``module:function``."""

CHECKOUT_ONLY = ("active_perception_ray", "benchmark_ray")
"""Files of scripts/ without a command: the Ray glue (the core never imports Ray) and its benchmark."""

DISTRIBUTED: dict[str, str] = {
    "ap-evaluate": "active_perception.backends",
    "ap-render-dataset": "active_perception.backends",
    "ap-reproduce-table1": "active_perception.backends",
    "ap-transfer-eval": "active_perception.backends",
    "ap-sweep": "active_perception.trial_runners",
    "ap-train-pretrained": "active_perception.trial_runners",
}
"""The commands that take ``--workers`` from the installed Ray glue, and the entry-point group they read."""

ENTRY_POINTS: dict[str, dict[str, str]] = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
    "entry-points"
]
"""The wheel's entry-point groups (besides its commands): where the commands find their backends."""


def repo_packages():
    return sorted(
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("sim", "perception", "policies")
        for p in (ROOT / top).rglob("__init__.py")
        if "__pycache__" not in p.parts
    )


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("packaging")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=SKIP)  # builds write build/ and *.egg-info: never into the checkout
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", tmp / "dist", src], check=True)
    (wheel,) = (tmp / "dist").glob("*.whl")
    target = tmp / "target"
    subprocess.run([*pip, "install", "--no-deps", "--no-index", "--target", target, wheel], check=True)
    return wheel, target


def test_wheel_holds_every_package_the_assets_and_the_policies(installed):
    wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for package in repo_packages():
        assert f"{package.replace('.', '/')}/__init__.py" in names, f"package {package} is missing from the wheel"
    for asset in (ROOT / "assets").rglob("*"):
        if asset.is_file():
            assert f"sim/mujoco/asset_files/{asset.relative_to(ROOT / 'assets').as_posix()}" in names, asset
    assert "policies/pretrained/episodes.json" in names
    assert "active_perception_ray.py" in names  # the Ray glue, a top-level module beside the core packages
    (entry_points,) = (n for n in names if n.endswith(".dist-info/entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "[active_perception.backends]\nray = active_perception_ray:RayBackend" in text
    assert "[active_perception.trial_runners]\nray = active_perception_ray:TuneBackend" in text
    assert any(n.startswith("policies/pretrained/ppo-att-square/") and n.endswith("model.zip") for n in names)


def test_installed_wheel_runs_a_mujoco_step_from_another_directory(installed, tmp_path):
    import json

    _, target = installed
    env = {**os.environ, "PYTHONPATH": str(target)}
    env.pop("MUJOCO_GL", None)  # the installed package selects the backend itself
    run = subprocess.run(
        [sys.executable, "-c", STEP], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    for key in ("sim", "policies", "assets", "scene", "checkpoint"):
        assert Path(out[key]).resolve().is_relative_to(target.resolve()), (key, out[key])
    assert Path(out["scene"]).is_file() and Path(out["checkpoint"]).is_file()
    assert out["measured"] == [True, False]


def test_every_script_is_a_command_of_the_same_main():
    """Each script in scripts/ is ``ap-<name>`` (``_`` as ``-``) and imports the main() its command runs."""
    scripts = sorted(p for p in (ROOT / "scripts").glob("*.py") if p.stem not in CHECKOUT_ONLY)
    assert sorted(COMMANDS) == sorted(f"ap-{p.stem.replace('_', '-')}" for p in scripts)
    for path in scripts:
        module, function = COMMANDS[f"ap-{path.stem.replace('_', '-')}"].split(":")
        imports = {
            (node.module, alias.name)
            for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.ImportFrom)
            for alias in node.names
        }
        assert (module, function) in imports, f"{path.name} is not a shell over {module}:{function}"


@pytest.mark.slow
def test_installed_commands_answer_help_from_a_scratch_venv(installed, tmp_path):
    """The wheel in a venv outside the checkout installs every command, each one answering --help."""
    wheel, _ = installed
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], check=True)
    python = venv / "bin" / "python"
    purelib = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # The dependencies come from this environment's site-packages (a path line: its .pth files, among them
    # an editable install of the checkout, are not read); the project itself only from the wheel.
    Path(purelib, "dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q", "--python", python]
    subprocess.run([*pip, "install", "--no-deps", "--no-index", wheel], check=True)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MUJOCO_GL")}
    where = subprocess.run(
        [python, "-c", "import policies, sim; print(policies.__file__); print(sim.__file__)"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert all(Path(p).resolve().is_relative_to(venv.resolve()) for p in where), where
    glue = subprocess.run(
        [python, "-c", "import active_perception_ray as glue; print(glue.__file__)"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert Path(glue).resolve().is_relative_to(venv.resolve()), glue
    for command in COMMANDS:
        res = subprocess.run(
            [venv / "bin" / command, "--help"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
        )
        assert res.returncode == 0, f"{command}: {res.stderr[-2000:]}"
        assert res.stdout.startswith("usage:"), f"{command}: {res.stdout[:200]}"
        # The Ray glue is installed with the wheel (Ray itself is this environment's): its flags are there.
        assert ("--workers WORKERS" in res.stdout) == (command in DISTRIBUTED), f"{command}: --workers"


def test_the_distributed_commands_are_those_with_a_backend():
    """Every command that takes --workers reads a group the wheel registers a Ray backend in."""
    assert set(DISTRIBUTED) <= set(COMMANDS)
    assert {group: set(entries) for group, entries in ENTRY_POINTS.items()} == {
        "active_perception.backends": {"ray"},
        "active_perception.trial_runners": {"ray"},
    }
    assert set(DISTRIBUTED.values()) == set(ENTRY_POINTS)
