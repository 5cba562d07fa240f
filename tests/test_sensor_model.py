"""sim.sensor_model: the paper's sensor and the calibrated twins; the estimated pose; the shared pose process."""

import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sim  # noqa: F401  (registers the environments)
from perception.camera import CameraPose, backproject, intrinsics_from_fovy, project
from perception.pose import (
    STANDARD_GNSS_POSE,
    PoseError,
    PoseErrorConfig,
    estimated_camera_pose,
    ground_shift,
    pose_error_advance,
    small_rotation,
)
from sim.config import SensorConfig
from sim.information import filter_update
from sim.landmark_env import LandmarkLocalization2DEnv
from sim.sensor_model import (
    OwnPose,
    PaperSensor,
    TwinCalibration,
    TwinSensor,
    load_calibration,
    make_sensor_model,
)
from sim.vec_env import LandmarkVecEnv

SQUARE = {"fov_shape": "square", "fov_size": 2.0}
NADIR = np.diag([1.0, -1.0, -1.0])  # camera x east, y south, z down: looking straight down


def toy_calibration(preset="toy", pose=None, detect=0.8) -> TwinCalibration:
    edges = np.array([-2.0, -0.5, 0.0, 0.5])
    k, b = 2, len(edges) - 1
    return TwinCalibration(
        preset=preset,
        edges=edges,
        objects=("a", "b"),
        detect=np.array([[1.0, detect, 0.5], [1.0, detect, 0.25]]),
        error_var=np.full((k, b), 1e-4),
        image_var=np.array([[1e-3, 2e-3, 4e-3]] * k),
        pose_variance=0.0 if pose is None else 1.0,
        footprint_half_side=2.0,
        pose=pose or OwnPose(),
    )


@pytest.mark.parametrize("rigid", [True, False])
def test_ground_shift_matches_back_projection_at_the_estimated_pose(rigid):
    rng = np.random.default_rng(0)
    intr = intrinsics_from_fovy(36.87, 100, 100)
    camera = CameraPose(np.array([1.0, -2.0, 6.0]), NADIR)
    points = np.c_[camera.position[:2] + rng.uniform(-2, 2, (20, 2)), np.zeros(20)]
    error = PoseError(np.array([0.8, -0.4, 1.5]), np.radians([0.5, -0.7, 1.0]))
    estimate = estimated_camera_pose(camera, error, None if rigid else NADIR)
    uv, depth = project(points, intr, camera)
    world = backproject(uv, depth, intr, estimate)
    exact = world[:, :2] - points[:, :2]
    shift = ground_shift(points[:, :2] - camera.position[:2], 6.0, np.r_[error.position, error.attitude], rigid)
    np.testing.assert_allclose(shift, exact, atol=2e-3)  # first order in the angles: below a few millimetres


def test_pose_error_advance_is_the_exact_gauss_markov_step():
    state, w = np.array([1.0, -1.0, 0.5, 0.01, 0.0, -0.02]), np.arange(6) / 10.0
    out = pose_error_advance(state, 3.0, STANDARD_GNSS_POSE, w)
    phi = np.exp(-3.0 / STANDARD_GNSS_POSE.taus)
    np.testing.assert_allclose(out, phi * state + STANDARD_GNSS_POSE.stds * np.sqrt(1 - phi**2) * w)


class OffsetSensor(PaperSensor):
    """The paper's sensor on a robot whose navigation error stays (almost exactly) where it is put."""

    pose = OwnPose(error=PoseErrorConfig(horizontal_std=1.0, position_tau=1e15, attitude_tau=1e15))


def test_a_constant_pose_offset_shifts_the_observation_and_the_soft_fov_by_it():
    env = LandmarkLocalization2DEnv(n_landmarks=2, sensor_model=OffsetSensor(SensorConfig()))
    obs, info = env.reset(seed=1, options={"landmarks": [[1.0, 0.0], [4.0, 4.0]], "agent": [0.0, 0.0]})
    offset = np.array([0.7, -0.3])
    env.pose_error = np.r_[offset, np.zeros(4)]
    mean, y = env.mean.copy(), env.information.copy()
    obs, _, _, _, info = env.step(np.array([0.5, 0.5]))
    np.testing.assert_allclose(obs[:2], info["agent"] + offset, atol=1e-5)
    np.testing.assert_allclose(info["estimated_agent"], info["agent"] + offset, atol=1e-5)
    z = np.array([info["measurements"].get(j, mean[j]) for j in range(2)])
    expected = filter_update(info["agent"] + offset, mean, y, z, info["measured"], env.task.sensor)
    np.testing.assert_allclose(info["information"], expected.info, rtol=1e-6)


def test_the_paper_sensor_keeps_the_true_pose_and_its_episodes():
    a = LandmarkLocalization2DEnv(n_landmarks=3)
    b = LandmarkLocalization2DEnv(n_landmarks=3, sensor_model="paper")
    for env in (a, b):
        env.reset(seed=4)
    for _ in range(3):
        oa, ra, *_ = a.step(np.array([0.3, -0.2]))
        ob, rb, *_, info = b.step(np.array([0.3, -0.2]))
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        np.testing.assert_array_equal(info["estimated_agent"], info["agent"])


def test_twin_detection_rule_noise_and_variance_follow_the_calibration():
    cal = toy_calibration()
    twin = TwinSensor(cal, SensorConfig(**SQUARE))
    n, draws = 4000, 1
    landmarks = np.array([[0.0, 0.0], [2.25, 0.0], [2.75, 0.0], [3.0, 3.0]])  # d = -2, 0.25, 0.75, beyond
    rng = np.random.default_rng(0)
    hits = np.zeros(4)
    for _ in range(n // draws):
        noise = 0.5 * rng.standard_normal((4, 2))
        r = twin.sense(np.zeros(2), landmarks, noise, {"detect": rng.random(4)}, np.zeros(6), np.arange(4))
        hits += r.measured
    rates = hits / n
    # Slot j shows object j % 2: slot 1 (object b) at bin 2 (0.25), slot 2 (object a) beyond the last edge.
    np.testing.assert_allclose(rates[:2], [1.0, 0.25], atol=0.03)
    assert rates[2] == 0 and rates[3] == 0
    r = twin.sense(np.zeros(2), landmarks, np.full((4, 2), 0.5), {"detect": np.zeros(4)}, np.zeros(6), np.arange(4))
    np.testing.assert_allclose(r.z[0], [0.01, 0.01])  # one σ of the episode's noise is one σ of the image error
    np.testing.assert_allclose(r.variance[:2], [1e-3, 4e-3])
    assert r.in_fov.tolist() == [True, False, False, False]


def test_twin_single_env_and_batched_env_agree():
    cal = toy_calibration(pose=OwnPose(error=STANDARD_GNSS_POSE, rigid=True, flight=("min_jerk", 2.0, 5.0, 3.0)))
    model = TwinSensor(cal, SensorConfig(**SQUARE))
    single = LandmarkLocalization2DEnv(n_landmarks=3, sensor_model=model, **SQUARE)
    venv = LandmarkVecEnv(2, n_landmarks=3, sensor_model=model, **SQUARE)
    venv.seed(7)
    obs_v = venv.reset()
    obs_s, _ = single.reset(seed=7)
    np.testing.assert_allclose(obs_v[0], obs_s, rtol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(single.task.horizon):
        actions = rng.uniform(-1, 1, (2, 2))
        obs_v, rew_v, done_v, infos = venv.step(actions)
        obs_s, rew_s, term, _, info = single.step(actions[0])
        assert rew_v[0] == pytest.approx(rew_s, rel=1e-5)
        assert infos[0]["sensed_info_return"] == pytest.approx(info["sensed_info_return"], rel=1e-9)
        if not term:
            np.testing.assert_allclose(obs_v[0], obs_s, rtol=1e-5, atol=1e-5)
    assert done_v[0] and term


@pytest.mark.parametrize("preset", ["realistic", "harsh"])
def test_committed_twins_pass_the_env_checkers(preset):
    env = gym.make("LandmarkLocalization2D-v0", n_landmarks=3, sensor_model=preset, **SQUARE)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(LandmarkLocalization2DEnv(n_landmarks=3, sensor_model=preset, **SQUARE), warn=True)
    cal = load_calibration(preset)
    assert cal.preset == preset and cal.source["command"].startswith("python -m policies.experiments.twin_calibration")
    assert cal.source["detections"] > 1000


def test_twin_episodes_are_reproducible_under_their_seed():
    def run(seed):
        env = LandmarkLocalization2DEnv(n_landmarks=5, sensor_model="harsh", **SQUARE)
        env.reset(seed=seed)
        out = [env.step(np.array([0.4, -0.6]))[0] for _ in range(5)]
        return np.array(out)

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_bad_sensor_models_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="neither a sensor model"):
        LandmarkLocalization2DEnv(n_landmarks=3, sensor_model="noisy")
    with pytest.raises(ValueError, match="camera footprint"):
        LandmarkLocalization2DEnv(n_landmarks=3, sensor_model="realistic")  # the disc FoV cannot be the camera's
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"version": 1, "preset": "x"}))
    with pytest.raises(ValueError, match="not a twin calibration"):
        make_sensor_model(bad, SensorConfig(**SQUARE))
    bad.write_text("{")
    with pytest.raises(ValueError, match="cannot read"):
        make_sensor_model(bad, SensorConfig(**SQUARE))
    with pytest.raises(ValueError, match="detection probabilities"):
        toy_calibration(detect=1.5)


def test_a_calibration_of_another_preset_or_setting_is_refused():
    pytest.importorskip("mujoco")
    from policies.experiments.twin_calibration import check_matches

    cal = load_calibration("realistic")
    check_matches(cal, "realistic")
    with pytest.raises(ValueError, match="does not match the MuJoCo preset 'harsh'"):
        check_matches(cal, "harsh")
    changed = TwinCalibration(**{**cal.__dict__, "scene": {**cal.scene, "resolution": 64}})
    with pytest.raises(ValueError, match="differs in resolution"):
        check_matches(changed, "realistic")


def test_calibration_round_trips_through_json(tmp_path):
    cal = toy_calibration(pose=OwnPose(error=STANDARD_GNSS_POSE, rigid=True, altitude=6.0))
    path = tmp_path / "toy.json"
    path.write_text(json.dumps(cal.to_json()))
    back = load_calibration(path)
    for name in ("edges", "detect", "error_var", "image_var"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cal, name))
    assert back.pose == cal.pose and back.objects == cal.objects


def test_small_rotation_first_order_is_the_cross_product():
    w = np.radians([0.5, -0.3, 1.0])
    d = np.array([1.5, -0.7, -6.0])
    assert np.allclose(small_rotation(w) @ d - d, np.cross(w, d), atol=1e-3 * math.hypot(*d))


def test_a_sensed_information_weight_adds_that_many_sensed_gains_to_the_reward_in_both_envs():
    cal = toy_calibration(pose=OwnPose(error=STANDARD_GNSS_POSE, rigid=True, flight=("min_jerk", 2.0, 5.0, 3.0)))
    model, weight = TwinSensor(cal, SensorConfig(**SQUARE)), 2.5
    envs = {w: LandmarkLocalization2DEnv(n_landmarks=3, sensor_model=model, sensed_info_weight=w, **SQUARE)
            for w in (0.0, weight)}  # fmt: skip
    venv = LandmarkVecEnv(2, n_landmarks=3, sensor_model=model, sensed_info_weight=weight, **SQUARE)
    venv.seed(7)
    venv.reset()
    for env in envs.values():
        env.reset(seed=7, options={"landmarks": [[0.5, 0.0], [1.0, 1.0], [9.0, -9.0]], "agent": [0.0, 0.0]})
    venv.set_options([{"landmarks": [[0.5, 0.0], [1.0, 1.0], [9.0, -9.0]], "agent": [0.0, 0.0]}, {}])
    venv.seed(7)
    venv.reset()
    rng, sensed = np.random.default_rng(0), 0.0
    for _ in range(envs[0.0].task.horizon):
        action = rng.uniform(-0.3, 0.3, 2)
        (_, paper, _, _, plain), (_, rew, term, _, info) = (env.step(action) for env in envs.values())
        _, rew_v, _, _ = venv.step(np.stack([action, action]))
        terms = info["reward_terms"]
        assert terms.keys() == {*(f"landmark_{j}" for j in range(3)), *(f"sensed_info_{j}" for j in range(3))}
        assert sum(terms.values()) == pytest.approx(rew, rel=1e-12, abs=1e-12)
        # The same flight and readings: the soft-FoV part is the paper's reward, the rest the sensed gains.
        assert sum(terms[f"landmark_{j}"] for j in range(3)) == paper
        assert plain["reward_terms"].keys() == {f"landmark_{j}" for j in range(3)}
        assert rew == pytest.approx(paper + weight * info["sensed_info_gain"].sum(), rel=1e-12, abs=1e-12)
        assert rew_v[0] == pytest.approx(rew, rel=1e-5)
        sensed += info["sensed_info_gain"].sum()
    assert term and sensed > 0  # landmarks were detected, so the sensed term was exercised
    with pytest.raises(ValueError, match="sensed_info_weight"):
        LandmarkLocalization2DEnv(n_landmarks=3, sensed_info_weight=-1.0)
