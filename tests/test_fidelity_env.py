"""The MuJoCo env's sensor chain per fidelity preset: flight, presets, hidden landmarks, NEES."""

import math
import warnings
from dataclasses import replace

import mujoco
import numpy as np
import pytest

import sim.mujoco  # noqa: F401  (GL backend first)
from perception.depth import StereoDepthConfig
from sim.mujoco import assets
from sim.mujoco.consistency import BiasComponent, ConsistencyFilter, nees, nees_interval
from sim.mujoco.env import FlightState, LandmarkLocalizationMuJoCoEnv, plan_flight
from sim.mujoco.fidelity import PRESETS, FidelityConfig
from sim.mujoco.flight import GRAVITY, NADIR_CAMERA, FlightConfig, tilt_angle


def quat_to_rot(q):
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=float))
    return m.reshape(3, 3)


@pytest.mark.parametrize("name", PRESETS)
def test_each_preset_compiles_and_steps_without_mujoco_warnings(name):
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=name)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            env.reset(seed=0, options={"landmarks": np.array([[0.5, 0.0], [3.0, 3.0], [-2.0, 1.0]]), "agent": [0, 0]})
            for a in ([0.2, 0.1], [1.0, 1.0], [-1.0, 0.0]):
                env.step(np.array(a))
        assert not np.any(env.data.warning.number), env.data.warning.number
        assert env.fidelity.name == name
    finally:
        env.close()


def test_tilt_during_a_known_acceleration_is_atan_a_over_g():
    realistic = FidelityConfig.preset("realistic")
    cfg = replace(
        realistic,
        flight=FlightConfig(profile="trapezoidal", step_duration=0.1),
        mount=replace(realistic.mount, residual_std=0.0),
    )
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=cfg)
    try:
        env.reset(seed=1, options={"landmarks": np.array([[5.0, 5.0], [6.0, 5.0], [5.0, 6.0]]), "agent": [0, 0]})
        env.step(np.array([1.0, 0.0]))
        log = env.flight_log
        a = np.linalg.norm(log["acceleration"][:, :2], axis=1)
        tilt = np.array([tilt_angle(quat_to_rot(q)) for q in log["quat"]])
        assert a.max() == pytest.approx(cfg.flight.max_acceleration)
        np.testing.assert_allclose(tilt, np.arctan(a / GRAVITY), atol=1e-9)
        body = env.data.mocap_quat[env.model.body_mocapid[env.model.body(assets.QUADROTOR_BODY).id]]
        assert tilt_angle(quat_to_rot(body)) == pytest.approx(math.atan(a[-1] / GRAVITY), abs=1e-9)
        # An exact gimbal holds the camera at the nadir whatever the body does.
        np.testing.assert_allclose(env.camera_pose().rotation, NADIR_CAMERA, atol=1e-9)
    finally:
        env.close()


def hidden_run(hide: bool, fidelity="realistic"):
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=fidelity)
    try:
        landmarks = np.array([[0.3, 0.2], [8.0, 8.0], [-8.0, -8.0]])
        env.reset(seed=3, options={"landmarks": landmarks, "agent": [0, 0]})
        if hide:  # the object sinks under the ground plane: the camera cannot see it
            env.data.mocap_pos[env.model.body_mocapid[env.model.body(assets.landmark_body(0)).id]][2] = -3.0
            mujoco.mj_forward(env.model, env.data)
        total, info = 0.0, {}
        for _ in range(3):
            _, reward, _, _, info = env.step(np.zeros(2))
            total += reward
        return total, info["sensed_return"], info["sensed_gain"]
    finally:
        env.close()


def test_a_hidden_landmark_gains_no_sensed_information_but_the_same_paper_reward():
    reward_seen, sensed_seen, gain_seen = hidden_run(hide=False)
    reward_hidden, sensed_hidden, gain_hidden = hidden_run(hide=True)
    assert gain_seen[0] > 0 and gain_hidden[0] == 0
    assert sensed_hidden < sensed_seen
    assert reward_hidden == pytest.approx(reward_seen, rel=0.02)


def test_rgb_detector_preset_associates_correctly_on_a_known_layout():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity="harsh", objects=("crate", "barrel", "tyre"))
    try:
        landmarks = np.array([[-0.9, 0.0], [0.9, 0.6], [0.2, -1.0]])
        env.reset(seed=2, options={"landmarks": landmarks, "agent": [0, 0]})
        env.mean[:] = landmarks + 0.3  # estimates near (not at) the truth: association by the gate
        _, _, _, _, info = env.step(np.zeros(2))
        assert info["measured"].all()
        err = np.linalg.norm(env.last_reading.detection.centres - landmarks, axis=1)
        bound = 5 * math.sqrt(env.fidelity.pose.horizontal_std**2 * 2) + 0.2
        assert (err < bound).all(), err
        # Swapped estimates would make the errors the landmark spacing (> 1 m); the pose offset is shared.
        offsets = env.last_reading.detection.centres - landmarks
        assert np.ptp(offsets, axis=0).max() < 0.3
    finally:
        env.close()


@pytest.mark.parametrize("name", PRESETS)
def test_preset_keywords_round_trip(name):
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=name)
    try:
        again = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=env.fidelity)
        try:
            assert again.fidelity == env.fidelity == FidelityConfig.preset(name)
            assert type(again.sensor) is type(env.sensor)
        finally:
            again.close()
    finally:
        env.close()


def test_bad_settings_give_clear_errors():
    with pytest.raises(ValueError, match="unknown fidelity preset"):
        LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity="perfect")
    with pytest.raises(ValueError, match="unknown segmentation source"):
        replace(FidelityConfig.preset("harsh"), segmentation="yolo")
    with pytest.raises(ValueError, match="subpixel_std"):
        StereoDepthConfig(subpixel_std=-0.1)
    with pytest.raises(ValueError, match="truncated_variance"):
        replace(FidelityConfig.preset("realistic"), truncated_variance=-1.0)
    with pytest.raises(ValueError, match="fidelity must be"):
        LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=3)
    with pytest.raises(ValueError, match="variance_scale"):
        replace(FidelityConfig.preset("ideal"), variance_scale=0.0)
    with pytest.raises(ValueError, match="max_error"):
        StereoDepthConfig(max_error=-1.0)


def test_two_envs_with_the_same_seed_agree_exactly():
    outs = []
    for _ in range(2):
        env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity="harsh")
        try:
            env.reset(seed=7)
            steps = [env.step(np.array([0.3, -0.2])) for _ in range(3)]
            outs.append((np.concatenate([s[0] for s in steps]), env.consistency.mean.copy()))
        finally:
            env.close()
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])


@pytest.mark.parametrize("name", ["realistic", "harsh", "ideal"])
def test_a_flights_end_pose_is_its_last_substep_to_the_bit(name):
    cfg = FidelityConfig.preset(name)
    state = FlightState.initial(cfg, np.random.default_rng(5))
    rng = np.random.default_rng(6)
    for _ in range(30):
        start = np.r_[rng.uniform(-8, 8, 2), 6.0]
        goal = start + np.r_[rng.uniform(-3, 3, 2), 0.0]
        flight = plan_flight(start, goal, cfg, state, 10)
        path, (pos, body, camera) = flight.path(), flight.end()
        assert pos.tobytes() == path.positions[-1].tobytes()
        assert body.tobytes() == path.bodies[-1].tobytes()
        assert camera.tobytes() == path.cameras[-1].tobytes()


def run_substeps(capture: bool, fidelity: str = "realistic"):
    """Observations and the quadrotor's state over a few steps, substeps captured for a video or not."""
    mode = "rgb_array" if capture else None
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=fidelity, render_mode=mode, capture_substeps=capture)
    try:
        env.reset(seed=2)
        out = []
        for a in ([0.6, -0.4], [-1.0, 0.2], [0.1, 0.9]):
            obs, reward, *_ = env.step(np.array(a))
            d = env.data
            out.append((obs, reward, d.time, d.mocap_quat.copy(), d.cam_xmat.copy(), env.flight_log["quat"].copy()))
            if capture:
                assert len(env.pop_substep_frames()) == env.scene_config.substeps - 1
        return out
    finally:
        env.close()


def test_skipping_the_substeps_nobody_films_changes_no_result():
    for plain, filmed in zip(run_substeps(False), run_substeps(True), strict=True):
        for a, b in zip(plain, filmed, strict=True):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()


def synthetic_nees(claimed_scale: float, episodes: int = 400, seed: int = 0) -> float:
    """A landmark measured 6 times with white noise plus a slowly varying bias, filtered with ``claimed_scale``."""
    rng = np.random.default_rng(seed)
    bias = BiasComponent("planar", 0.05, 10.0)
    v = 0.02**2
    filt = ConsistencyFilter([replace(bias, std=bias.std * claimed_scale)])
    values = []
    for _ in range(episodes):
        truth = rng.normal(0.0, 0.5, (1, 2))
        filt.reset(truth + rng.normal(0.0, 0.5, (1, 2)), 0.25)
        b = rng.normal(0.0, bias.std, 2)
        for _ in range(6):
            phi = math.exp(-2.0 / bias.tau)
            b = phi * b + bias.std * math.sqrt(1 - phi**2) * rng.standard_normal(2)
            filt.predict(2.0)
            z = truth + b + rng.normal(0.0, math.sqrt(v), (1, 2))
            filt.update(np.array([True]), z, np.array([v * claimed_scale**2]), np.zeros(2))
        values.extend(filt.nees(truth))
    return float(np.mean(values))


def test_nees_of_a_consistent_filter_lies_in_the_interval_and_an_overconfident_one_does_not():
    low, high = nees_interval(400)
    assert low <= synthetic_nees(1.0) <= high
    assert synthetic_nees(0.5) > high
    assert nees(np.array([[1.0, 0.0]]), np.eye(2)[None])[0] == pytest.approx(1.0)
    assert nees_interval(30) == pytest.approx((1.35, 2.78), abs=0.01)


def test_the_chase_camera_keeps_its_world_orientation():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity="realistic")
    try:
        cam = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA, assets.CHASE_CAMERA)
        env.reset(seed=0)
        before = env.data.cam_xmat[cam].copy()
        env.data.mocap_quat[env.model.body_mocapid[env.model.body(assets.QUADROTOR_BODY).id]] = [0.98, 0.2, 0.0, 0.0]
        mujoco.mj_forward(env.model, env.data)
        np.testing.assert_allclose(env.data.cam_xmat[cam], before, atol=1e-12)
    finally:
        env.close()


def test_realistic_measures_a_landmark_cut_by_the_border_and_ideal_does_not():
    landmarks = np.array([[1.95, 0.2], [9.0, 9.0], [-9.0, -9.0]])
    measured = {}
    for name in ("ideal", "realistic"):
        env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=name, objects=("barrel",))
        try:
            env.reset(seed=4, options={"landmarks": landmarks, "agent": [0, 0]})
            _, _, _, _, info = env.step(np.zeros(2))
            measured[name] = bool(info["measured"][0])
            if measured[name]:
                assert info["truncated"][0]
                assert np.linalg.norm(info["estimates"][0] - landmarks[0]) < 0.2
        finally:
            env.close()
    assert measured == {"ideal": False, "realistic": True}
