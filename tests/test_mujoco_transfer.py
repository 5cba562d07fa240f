"""policies.experiments.transfer (scripts/transfer_eval.py) end to end, with a tiny PPO-att model trained here."""

import json

import pytest
from conftest import write_manifest
from stable_baselines3 import PPO

from policies.episodes import EpisodeSet, episode_seeds
from policies.experiments import transfer
from policies.networks import policy_class, policy_kwargs
from policies.rollouts import model_actor, run_batch, run_episode
from sim.landmark_env import LandmarkLocalization2DEnv

SEEDS = (0, 10, 100)


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    env = LandmarkLocalization2DEnv(n_landmarks=3, fov_shape="square", fov_size=2.0)
    model = PPO(
        policy_class("ppo-att"),
        env,
        n_steps=64,
        batch_size=32,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs=policy_kwargs("ppo-att"),
    )
    model.learn(128)
    for seed in SEEDS:
        path = root / "n3" / f"seed{seed}" / "model.zip"
        path.parent.mkdir(parents=True)
        model.save(path)
        write_manifest(path, "ppo-att", {"n_landmarks": 3, "sensor": {"fov_shape": "square", "fov_size": 2.0}})
    return root


@pytest.fixture(scope="module")
def episodes_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("episodes") / "episodes.json"
    episodes = [
        {"landmarks": [[1.0, 1.0], [-3.0, 2.0], [4.0, -4.0]], "agent": [0.0, 0.0]},
        {"landmarks": [[-1.0, 0.5], [2.0, 3.0], [-5.0, -5.0]], "agent": [1.0, -1.0]},
        {"landmarks": [[0.0, -2.0], [3.0, 0.0], [-2.0, 4.0]], "agent": [-1.0, 1.0]},
    ]
    path.write_text(json.dumps({"configs": {"3": {"horizon": 8, "bound": 8, "episodes": episodes}}}))
    return path


def run_script(capsys, *args):
    rc = transfer.main([str(a) for a in args])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def test_transfer_eval_writes_results_table_figures_and_video(tiny_models, episodes_file, tmp_path, capsys):
    out = tmp_path / "out"
    rc, _, err = run_script(
        capsys, "--episodes", episodes_file, "--models", tiny_models, "--landmarks", 3, "--limit", 2,
        "--fidelity", "ideal", "realistic", "--methods", "ppo-att-square", "greedy", "--out", out,
    )  # fmt: skip
    assert rc == 0, err
    doc = json.loads((out / "results.json").read_text())
    rows = {(r["env"], r["method"], r["fidelity"]): r for r in doc["results"]}
    sides = {("2d", None), ("twin", "ideal"), ("twin", "realistic"), ("mujoco", "ideal"), ("mujoco", "realistic")}
    assert set(rows) == {(e, m, f) for m in ("ppo-att-square", "greedy") for e, f in sides}
    schema = {"env", "method", "fidelity", "landmarks", "reward_mean", "sensed_info_mean", "sensed_reward_mean"}
    schema |= {"detections_mean", "detections_in_fov_mean", "mae", "nees_mean", "nees_image_mean", "episodes"}
    for row in rows.values():
        assert schema <= set(row)
        assert row["landmarks"] == 3 and len(row["episodes"]) == 2
        assert row["detections_in_fov_mean"] <= row["detections_mean"]
    assert rows["2d", "greedy", None]["nees_mean"] is None
    assert rows["mujoco", "greedy", "realistic"]["nees_samples"] >= 1
    assert [(t["method"], t["fidelity"]) for t in doc["twin"]] == [
        (m, f) for m in ("ppo-att-square", "greedy") for f in ("ideal", "realistic")
    ]
    assert [k["fidelity"] for k in doc["ranking"]] == ["ideal", "realistic"]
    table = (out / "transfer.md").read_text()
    assert "twin" in table and "NEES" in table and "Ranking" in table
    assert (out / "trajectories_n3.png").stat().st_size > 0
    assert (out / "trajectories_n3_ideal.png").stat().st_size > 0
    assert (out / "episode_n3.mp4").stat().st_size > 0


def test_transfer_eval_reports_missing_models(episodes_file, tmp_path, capsys):
    rc, _, err = run_script(capsys, "--episodes", episodes_file, "--models", tmp_path / "none", "--out", tmp_path / "o")
    assert rc == 2 and "missing checkpoints" in err
    rc, _, err = run_script(capsys, "--episodes", tmp_path / "nope.json", "--out", tmp_path / "o")
    assert rc == 2 and "does not exist" in err


def test_twin_row_of_hand_built_rows():
    """Twin 11 detections / 22 sensed info / MAE 0.21 against MuJoCo 10 / 20 / 0.20: ratios 1.1, 1.1, 1.05."""
    mj = {"method": "m", "fidelity": "harsh", "landmarks": 5, "detections_mean": 10.0, "sensed_info_mean": 20.0,
          "mae": 0.20}  # fmt: skip
    twin = {**mj, "detections_mean": 11.0, "sensed_info_mean": 22.0, "mae": 0.21}
    row = transfer.twin_row(twin, mj)
    assert row == {"method": "m", "fidelity": "harsh", "landmarks": 5, "detections_ratio": 1.1,
                   "sensed_info_ratio": 1.1, "mae_ratio": 1.05, "within_target": True}  # fmt: skip
    assert not transfer.twin_row({**twin, "mae": 0.23}, mj)["within_target"]


def test_ranking_rows_compare_the_policy_with_each_baseline():
    def row(method, value):
        return {"env": "mujoco", "method": method, "fidelity": "realistic", "landmarks": 5, "sensed_info_mean": value}

    rows = [row("p", 30.0), row("greedy", 25.0), row("icr", 31.0), row("random", 5.0), row("oracle", 40.0)]
    (k,) = transfer.ranking_rows(rows, "p")
    assert k["above"] == ["greedy", "random"] and k["below"] == ["icr"] and k["oracle_ratio"] == 0.75


def test_single_env_rollout_matches_the_batched_one(tiny_models, episodes_file):
    """The transfer's 2-D column runs the same episodes as the batched evaluation (same numbers to float32)."""
    data = json.loads(episodes_file.read_text())["configs"]["3"]
    es = EpisodeSet(3, data["horizon"], data["bound"], data["episodes"])
    task = transfer.transfer_task(es)
    actor = model_actor(PPO.load(tiny_models / "n3" / "seed0" / "model.zip", device="cpu"))
    seeds = episode_seeds(range(3))
    batched = run_batch(actor, task, es.episodes, seeds)
    env = LandmarkLocalization2DEnv(task=task)
    single = [run_episode(actor, env, ep, s) for ep, s in zip(es.episodes, seeds, strict=True)]
    for a, b in zip(batched, single, strict=True):
        assert a.reward == pytest.approx(b.reward, rel=1e-6) and a.mae == pytest.approx(b.mae, rel=1e-5)
        assert a.trajectory == pytest.approx(b.trajectory, abs=1e-5)
        assert 0 <= b.measurements <= task.n_landmarks * task.horizon  # one per landmark and step at most
    assert sum(b.measurements for b in single) > 0  # the sensor did measure


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--limit", "0"], "argument --limit: must be a positive integer"),
        (["--depth-noise", "nan"], "argument --depth-noise: must be a finite number >= 0"),
        (["--landmarks", "-3"], "argument --landmarks: must be a positive integer"),
    ],
)
def test_transfer_eval_bad_flags_are_one_line(episodes_file, tmp_path, capsys, extra, message):
    rc, _, err = run_script(capsys, "--episodes", episodes_file, "--out", tmp_path / "o", *extra)
    assert rc == 2 and message in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_transfer_eval_truncated_checkpoint_is_one_line(tiny_models, episodes_file, tmp_path, capsys):
    import shutil

    root = tmp_path / "models"
    shutil.copytree(tiny_models, root)
    broken = root / "n3" / "seed100" / "model.zip"
    broken.write_bytes(broken.read_bytes()[:400])
    rc, _, err = run_script(capsys, "--episodes", episodes_file, "--models", root, "--out", tmp_path / "o")
    assert rc == 2 and str(broken) in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def _twin_run(capsys, tiny_models, episodes_file, out, *extra):
    rc, _, err = run_script(capsys, "--episodes", episodes_file, "--models", tiny_models, "--envs", "twin",
                            "--fidelity", "harsh", "--no-video", "--out", out, *extra)  # fmt: skip
    assert rc == 0, err
    return json.loads((out / "results.json").read_text())


def test_a_twin_calibration_file_replaces_the_presets_twin(tiny_models, episodes_file, tmp_path, capsys):
    import hashlib

    from sim.sensor_model import calibration_path

    committed = _twin_run(capsys, tiny_models, episodes_file, tmp_path / "committed")
    assert "twin_calibrations" not in committed  # the committed twins write what they wrote before the flag
    same = tmp_path / "same.json"
    same.write_bytes(calibration_path("harsh").read_bytes())
    again = _twin_run(capsys, tiny_models, episodes_file, tmp_path / "same", "--twin-calibration", same)
    assert again["results"] == committed["results"]
    digest = hashlib.sha256(same.read_bytes()).hexdigest()
    assert again["twin_calibrations"] == {"harsh": {"path": str(same), "sha256": digest}}
    doc = json.loads(same.read_text())
    doc["pose"]["error"]["horizontal_std"] = 1e-6  # the same twin with a navigation error of nothing
    exact = tmp_path / "exact.json"
    exact.write_text(json.dumps(doc))
    what_if = _twin_run(capsys, tiny_models, episodes_file, tmp_path / "exact", "--twin-calibration", exact)
    assert [r["mae"] for r in what_if["results"]] != [r["mae"] for r in committed["results"]]
    assert f"harsh from `{exact}`" in (tmp_path / "exact" / "transfer.md").read_text()


@pytest.mark.parametrize(
    ("change", "extra", "message"),
    [
        (None, ["--envs", "mujoco"], "add twin to --envs"),
        (None, ["--fidelity", "realistic"], "is not among --fidelity ['realistic']"),
        ("preset", [], "does not match the MuJoCo preset 'realistic'"),
        ("garbage", [], "cannot read a twin calibration"),
    ],
)
def test_bad_twin_calibration_files_are_one_line(episodes_file, tmp_path, capsys, change, extra, message):
    from sim.sensor_model import calibration_path

    path = tmp_path / "cal.json"
    text = calibration_path("harsh").read_text()
    if change == "preset":  # the harsh fit renamed realistic: the preset settings it was made with differ
        doc = json.loads(text)
        doc["preset"] = "realistic"
        text = json.dumps(doc)
    path.write_text("{not json" if change == "garbage" else text)
    fidelity = ["--fidelity", "realistic"] if change == "preset" else ["--fidelity", "harsh"]
    args = ["--episodes", episodes_file, "--envs", "twin", *fidelity, *extra, "--twin-calibration", path]
    rc, _, err = run_script(capsys, *args, "--out", tmp_path / "o")
    assert rc == 2 and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()
