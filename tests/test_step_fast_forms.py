"""The MuJoCo step's fast forms equal, to the bit, the forms they stand in for (docs/MUJOCO.md, Speed)."""

import copy
import math

import numpy as np
import pytest

from perception.association import LandmarkPrediction
from perception.camera import CameraPose, backproject, backproject_pixels, intrinsics_from_fovy
from perception.depth import stereo_depth, valid_depth
from perception.detection import BACKGROUND, _hull_centre, planar_centre
from perception.pose import PoseError
from perception.segmentation import mask_invalid_depth, perturb_boundaries
from sim.mujoco.consistency import _inv, _solve
from sim.mujoco.fidelity import FidelityConfig, SensorFrame, filter_landmark_depth, perceive
from sim.mujoco.flight import NADIR_CAMERA

INTR = intrinsics_from_fovy(math.degrees(2 * math.atan(2 / 6)), 100, 100)
N_LANDMARKS = 5


@pytest.mark.parametrize("preset", ["ideal", "realistic", "paper"])
def test_a_frame_without_landmark_pixels_gives_what_the_whole_chain_gives(preset):
    config = FidelityConfig.preset(preset)
    depth = (6.0 + 0.01 * np.random.default_rng(0).random((100, 100))).astype(np.float32)
    labels = np.full((100, 100), BACKGROUND, dtype=np.int32)
    frame = SensorFrame(depth, labels, None, CameraPose(np.array([0.0, 0.0, 6.0]), NADIR_CAMERA), None, INTR)
    prediction = LandmarkPrediction.independent(np.zeros((N_LANDMARKS, 2)), 1.0)
    error = PoseError(np.zeros(3), np.zeros(3))
    fast_rng, chain_rng = np.random.default_rng(1), np.random.default_rng(1)
    det, fast_depth, fast_labels = perceive(frame, error, prediction, config, fast_rng)
    # The stages the shortcut skips, run by hand: none changes a pixel or draws a number.
    seen = perturb_boundaries(labels, config.boundary, chain_rng)
    noisy = stereo_depth(depth, config.depth, INTR.fx, chain_rng, where=seen != BACKGROUND)
    seen = mask_invalid_depth(seen, valid_depth(noisy))
    if config.depth_filter_px:
        noisy = filter_landmark_depth(noisy, seen, config.depth_filter_px)
    assert fast_depth.dtype == noisy.dtype and fast_depth.tobytes() == noisy.tobytes()
    assert fast_labels.dtype == seen.dtype and np.array_equal(fast_labels, seen)
    assert fast_rng.bit_generator.state == chain_rng.bit_generator.state
    assert not det.detected.any() and not det.pixels.any() and det.pixels.dtype == np.int64
    assert not det.truncated.any() and not det.occluded.any() and not det.centres.any()


def test_the_posteriors_lapack_calls_equal_numpys_wrappers():
    rng = np.random.default_rng(2)
    for _ in range(50):
        a = rng.normal(size=(2, 2))
        s = a @ a.T + np.eye(2) * rng.uniform(1e-8, 1.0)
        b = rng.normal(size=2)
        assert _solve(s, b).tobytes() == np.linalg.solve(s, b).tobytes()
        assert _inv(s).tobytes() == np.linalg.inv(s).tobytes()


def test_pixel_backprojection_equals_backproject_of_the_pixel_centres():
    rng = np.random.default_rng(3)
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    pose = CameraPose(np.array([0.3, -2.0, 6.0]), rotation)
    for count in (0, 1, 7, 300):
        rows, cols = rng.integers(0, 100, count), rng.integers(0, 100, count)
        depth = (5.0 + rng.random(count)).astype(np.float32)
        centres = np.stack([cols + 0.5, rows + 0.5], axis=-1)
        expected = backproject(centres, depth, INTR, pose)
        assert backproject_pixels(rows, cols, depth, INTR, pose).tobytes() == expected.tobytes()


def test_a_remembered_hull_centre_is_the_computed_one_and_a_copy():
    xy = np.random.default_rng(4).random((200, 2))
    first = _hull_centre(xy)
    first[:] = np.nan  # the caller's copy: the remembered centre stays intact
    again = _hull_centre(xy.copy())
    assert again.tobytes() == planar_centre(xy).tobytes()


def _reference_move_robot(agent, pose_error, action, noise, draw, scale, pose):
    """move_robot as written with np.clip and np.linalg.norm (the forms the fast one stands in for)."""
    from perception.pose import pose_error_advance

    moved = agent + scale * np.clip(action, -1.0, 1.0) + noise
    if pose.enabled:
        dt = pose.durations(np.linalg.norm(moved - agent, axis=-1))
        pose_error = pose_error_advance(pose_error, dt, pose.error, draw)
    return moved, pose_error


@pytest.mark.parametrize("preset", ["realistic", "harsh"])
def test_the_robots_move_equals_the_clip_and_norm_forms(preset):
    from sim.landmark_task import move_robot
    from sim.mujoco.fidelity import own_pose

    pose = own_pose(FidelityConfig.preset(preset), 6.0)
    rng = np.random.default_rng(5)
    edges = [0.0, -0.0, 1.0, -1.0, 1.5, -7.0, np.nextafter(1.0, 2.0), np.nextafter(-1.0, -2.0)]
    for lead in [(), (4,)]:
        for _ in range(40):
            agent = rng.normal(size=(*lead, 2)) * 10
            action = rng.choice(edges + list(rng.uniform(-2, 2, 4)), size=(*lead, 2))
            noise, draw = rng.normal(size=(*lead, 2)) * 0.1, rng.normal(size=(*lead, 6))
            error = rng.normal(size=(*lead, 6)) * 0.01
            fast = move_robot(agent, error, action, noise, draw, 0.7, pose)
            slow = _reference_move_robot(agent, error, action, noise, draw, 0.7, pose)
            assert all(f.tobytes() == s.tobytes() and f.shape == s.shape for f, s in zip(fast, slow, strict=True))


def test_an_actions_finiteness_check_refuses_what_it_did():
    from sim.dynamics import check_action

    for bad in ([np.nan, 0.0], [0.0, np.inf], [-np.inf, np.nan]):
        with pytest.raises(ValueError, match="finite"):
            check_action(np.array(bad))
    assert check_action(np.array([0.5, -2.0], dtype=np.float32)).tolist() == [0.5, -2.0]


def test_the_pose_errors_cached_statistics_are_the_built_ones_and_read_only():
    from perception.pose import PoseErrorConfig

    config = PoseErrorConfig(horizontal_std=0.3, vertical_std=0.2, tilt_std=0.5, yaw_std=1.5, attitude_tau=7.0)
    t, y = math.radians(0.5), math.radians(1.5)
    assert config.stds.tobytes() == np.array([0.3, 0.3, 0.2, t, t, y]).tobytes()
    assert config.taus.tobytes() == np.array([60.0] * 3 + [7.0] * 3).tobytes()
    assert config.stds is config.stds and not config.stds.flags.writeable and not config.taus.flags.writeable
    assert config == PoseErrorConfig(horizontal_std=0.3, vertical_std=0.2, tilt_std=0.5, yaw_std=1.5, attitude_tau=7.0)


def test_the_posteriors_in_place_predict_equals_the_product_form():
    from sim.mujoco.consistency import ConsistencyFilter, bias_components

    config = FidelityConfig.preset("harsh")
    fast = ConsistencyFilter(bias_components(config, 6.0))
    rng = np.random.default_rng(6)
    fast.reset(rng.normal(size=(N_LANDMARKS, 2)), 0.25, rng.uniform(0.0, 0.01, N_LANDMARKS))
    fast.cov = fast.cov + 0.01 * rng.normal(size=fast.cov.shape)  # dense blocks: every entry counts
    for dt in (2.0, 2.0, 2.7, 0.0):
        cov, mean = fast.cov.copy(), fast.mean.copy()
        fast.predict(dt)
        _, phi, rows, cols, noise = fast._transition
        assert fast.cov.tobytes() == (cov * rows * cols + noise).tobytes()
        assert fast.mean.tobytes() == (mean * phi).tobytes()


def test_an_update_without_detections_changes_nothing():
    from sim.mujoco.consistency import ConsistencyFilter, bias_components

    posterior = ConsistencyFilter(bias_components(FidelityConfig.preset("realistic"), 6.0))
    posterior.reset(np.ones((N_LANDMARKS, 2)), 0.25, 0.001)
    mean, cov = posterior.mean.copy(), posterior.cov.copy()
    posterior.update(np.zeros(N_LANDMARKS, dtype=bool), np.full((N_LANDMARKS, 2), np.nan), np.ones(N_LANDMARKS), [0, 0])
    assert posterior.mean.tobytes() == mean.tobytes() and posterior.cov.tobytes() == cov.tobytes()
    assert not posterior.measured.any() and posterior.rejected == 0


@pytest.mark.parametrize("preset", ["realistic", "paper"])
def test_true_labels_read_only_the_predictions_size(preset):
    """The env hands the chain the prior's prediction at presets with true labels: any of that size gives the same."""
    config = FidelityConfig.preset(preset)
    rng = np.random.default_rng(8)
    depth = (6.0 + 0.01 * rng.random((100, 100))).astype(np.float32)
    labels = np.full((100, 100), BACKGROUND, dtype=np.int32)
    labels[40:60, 30:55], labels[0:12, 70:90] = 1, 3
    depth[labels != BACKGROUND] -= 0.5
    frame = SensorFrame(depth, labels, None, CameraPose(np.array([0.2, 0.1, 6.0]), NADIR_CAMERA), None, INTR)
    error = PoseError(np.array([0.1, -0.05, 0.0]), np.array([0.001, 0.0, 0.002]))
    reach = np.full(N_LANDMARKS, 0.4)
    out = []
    prior = LandmarkPrediction.independent(np.zeros((N_LANDMARKS, 2)), 1.0)
    current = LandmarkPrediction.independent(rng.normal(size=(N_LANDMARKS, 2)), rng.uniform(0.1, 3.0, N_LANDMARKS))
    for prediction in (prior, current):
        chain_rng = np.random.default_rng(9)
        det, noisy, seen = perceive(frame, error, prediction, config, chain_rng, reach=reach)
        out.append((det, noisy.tobytes(), seen.tobytes(), chain_rng.bit_generator.state))
    (det_a, *rest_a), (det_b, *rest_b) = out
    assert det_a.detected.any() and rest_a == rest_b
    for field in ("detected", "centres", "pixels", "truncated", "occluded"):
        assert getattr(det_a, field).tobytes() == getattr(det_b, field).tobytes()


def test_placing_the_scene_computes_what_mj_forward_does():
    import mujoco

    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv, _place

    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=N_LANDMARKS, fidelity="realistic", distractors=2, terrain=0.2)
    try:
        assert env._placement_only
        env.reset(seed=3)
        rng = np.random.default_rng(4)
        fields = ("xpos", "xquat", "xmat", "geom_xpos", "geom_xmat", "cam_xpos", "cam_xmat", "light_xpos", "light_xdir",
                  "subtree_com", "site_xpos")  # fmt: skip
        for _ in range(5):
            env.step(rng.uniform(-1, 1, 2))  # flies through _place
            placed = {name: getattr(env.data, name).copy() for name in fields}
            forward = mujoco.MjData(env.model)
            forward.mocap_pos[:], forward.mocap_quat[:] = env.data.mocap_pos, env.data.mocap_quat
            mujoco.mj_forward(env.model, forward)
            fresh = mujoco.MjData(env.model)
            fresh.mocap_pos[:], fresh.mocap_quat[:] = env.data.mocap_pos, env.data.mocap_quat
            _place(env.model, fresh)
            assert forward.ncon == 0
            for name in fields:
                assert getattr(forward, name).tobytes() == placed[name].tobytes() == getattr(fresh, name).tobytes()
    finally:
        env.close()


def test_the_renderers_currency_check_notices_another_context():
    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

    first = LandmarkLocalizationMuJoCoEnv(n_landmarks=N_LANDMARKS, fidelity="ideal")
    second = LandmarkLocalizationMuJoCoEnv(n_landmarks=N_LANDMARKS, fidelity="ideal")
    try:
        for env in (first, second):
            env.reset(seed=0)
        first.sensor_images()
        assert first.renderer._is_current() == (first.renderer._backend == "egl")
        depth, labels = second.sensor_images()
        assert not first.renderer._is_current()
        again = first.sensor_images()  # made current again, and renders its own scene
        assert again[0].shape == depth.shape and again[1].dtype == labels.dtype
    finally:
        first.close()
        second.close()


def _reference_measure(sensor, data, error, commanded, prediction, rng):
    """SensorChain.measure through the whole chain (perceive's own shortcut included), the depth computed at once."""
    from sim.mujoco.sensor import false_associations

    cfg = sensor.fidelity
    depth, labels = sensor.images(data)
    frame = SensorFrame(depth, labels, None, sensor.pose(data), commanded, sensor.intrinsics)
    det, noisy, seen = perceive(frame, error, prediction, cfg, rng, reach=sensor.reach)
    white = cfg.variance_scale * sensor.image_variance(det)
    wrong = false_associations(det.detected, seen, labels)
    return det, noisy, seen, white + sensor._constants()[0], white, wrong


@pytest.mark.parametrize("preset", ["ideal", "realistic"])
def test_a_reading_without_landmark_pixels_is_the_whole_chains(preset):
    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=N_LANDMARKS, fidelity=preset)
    try:
        env.reset(seed=1)
        rng, seen = np.random.default_rng(2), {True: 0, False: 0}
        for _ in range(60):
            if env.step(rng.uniform(-1, 1, 2))[2]:
                env.reset()
                continue
            error = PoseError(env.pose_error[:3], env.pose_error[3:])
            prediction = LandmarkPrediction.independent(env.mean, 1.0)
            f = env._flight
            fast_rng, chain_rng = copy.deepcopy(f.rng), copy.deepcopy(f.rng)
            reading = env.sensor.measure(env.data, error, f.commanded, prediction, fast_rng)
            det, noisy, labels, variance, white, wrong = _reference_measure(
                env.sensor, env.data, error, f.commanded, prediction, chain_rng
            )
            seen[bool(det.detected.any() or det.pixels.any())] += 1
            assert fast_rng.bit_generator.state == chain_rng.bit_generator.state
            for field in ("detected", "centres", "pixels", "truncated", "occluded"):
                ours, theirs = getattr(reading.detection, field), getattr(det, field)
                assert ours.dtype == theirs.dtype and ours.tobytes() == theirs.tobytes()
            for ours, theirs in ((reading.depth, noisy), (reading.labels, labels), (reading.variance, variance),
                                 (reading.image_variance, white), (reading.false_association, wrong)):  # fmt: skip
                assert ours.dtype == theirs.dtype and ours.shape == theirs.shape and ours.tobytes() == theirs.tobytes()
            assert reading.depth is reading.depth  # computed once
        assert seen[False] > 0  # frames without a landmark pixel were among them
    finally:
        env.close()


def test_one_landmark_in_view_is_never_occluded_as_the_pixel_pairs_say():
    from perception.detection import DetectionConfig, _flags, _occluded_pixels, detect_landmarks

    rng = np.random.default_rng(10)
    pose = CameraPose(np.array([0.0, 0.0, 6.0]), NADIR_CAMERA)
    for count in (1, 1, 2, 3):
        depth = (6.0 - rng.random((100, 100))).astype(np.float32)
        labels = np.full((100, 100), BACKGROUND, dtype=np.int32)
        for j in rng.choice(N_LANDMARKS, count, replace=False):
            r, c = rng.integers(0, 80, 2)
            labels[r : r + 25, c : c + 25] = j
        det = detect_landmarks(depth, labels, INTR, pose, N_LANDMARKS)
        pairs = _occluded_pixels(labels, depth, DetectionConfig().occlusion_margin)
        expected = _flags(np.concatenate(pairs), N_LANDMARKS)
        assert det.occluded.dtype == expected.dtype and np.array_equal(det.occluded, expected)


@pytest.mark.parametrize("profile", ["min_jerk", "trapezoidal", "linear"])
@pytest.mark.parametrize("mount", ["gimbal", "rigid"])
def test_a_flights_end_pose_is_its_last_substep_also_when_stretched(profile, mount):
    from dataclasses import replace

    from sim.mujoco.env import FlightState, plan_flight

    base = FidelityConfig.preset("harsh")
    cfg = replace(base, flight=replace(base.flight, profile=profile), mount=replace(base.mount, mount=mount))
    state = FlightState.initial(cfg, np.random.default_rng(11))
    rng = np.random.default_rng(12)
    for reach in (0.0, 0.5, 3.0, 12.0, 40.0):  # standing still, nominal and stretched durations
        for _ in range(8):
            start = np.r_[rng.uniform(-8, 8, 2), 6.0]
            goal = start + np.r_[rng.uniform(-reach, reach, 2), 0.0]
            flight = plan_flight(start, goal, cfg, state, 10)
            assert not flight.times.flags.writeable
            path, (pos, body, camera) = flight.path(), flight.end()
            assert pos.tobytes() == path.positions[-1].tobytes()
            assert body.tobytes() == path.bodies[-1].tobytes()
            assert camera.tobytes() == path.cameras[-1].tobytes()


def test_small_rotation_of_floats_is_small_rotation():
    from perception.pose import small_rotation, small_rotation_of

    for angles in np.random.default_rng(13).normal(scale=0.05, size=(20, 3)):
        assert small_rotation_of(*angles.tolist()).tobytes() == small_rotation(angles).tobytes()


def test_the_observation_cast_while_concatenating_equals_the_cast_after():
    from sim import observation

    rng = np.random.default_rng(14)
    for lead in [(), (3,), (2, 4)]:
        for n in (1, 5, 9):
            agent = rng.normal(size=(*lead, 2)) * 1e3
            info, mean = np.exp(rng.normal(size=(*lead, n, 2)) * 20), rng.normal(size=(*lead, n, 2))
            mean.flat[0], mean.flat[-1] = -0.0, np.nan
            flat = [agent, info.reshape(*lead, -1), mean.reshape(*lead, -1)]
            expected = np.concatenate(flat, axis=-1).astype(np.float32)
            built = observation.build(agent, info, mean)
            assert built.dtype == expected.dtype and built.shape == expected.shape
            assert built.tobytes() == expected.tobytes()


def test_the_belief_update_equals_its_summed_forms():
    from sim.information import sensed_update
    from sim.landmark_task import Belief, make_task, update_belief
    from sim.sensor_model import Reading

    sensor = make_task(n_landmarks=N_LANDMARKS, fov_shape="square", fov_size=2.0).sensor
    rng = np.random.default_rng(15)
    for lead in [(), (3,)]:
        for _ in range(20):
            infos = np.exp(rng.normal(size=(3, *lead, N_LANDMARKS, 2)))
            belief = Belief(rng.normal(size=(*lead, N_LANDMARKS, 2)), *infos)
            measured = rng.random((*lead, N_LANDMARKS)) < 0.4
            var = rng.uniform(1e-4, 0.5, (*lead, N_LANDMARKS))
            z = rng.normal(size=(*lead, N_LANDMARKS, 2))
            reading = Reading(measured, z, var, measured)
            out = update_belief(belief, reading, rng.normal(size=(*lead, 2)), sensor)
            for gains, total in ((out.gains, out.reward), (out.sensed_gains, out.sensed_reward),
                                 (out.measured_gains, out.measured_reward)):  # fmt: skip
                assert np.asarray(total).tobytes() == np.asarray(gains.sum(axis=-1)).tobytes()
            mask = rng.random((*lead, N_LANDMARKS)) < 0.8
            for m in (None, mask):
                added = np.where(measured[..., None], 1.0 / np.where(measured[..., None], var[..., None], 1.0), 0.0)
                if m is not None:
                    added = np.where((measured & m)[..., None], added, 0.0)
                prior = belief.sensed_info if m is None else np.where(m[..., None], belief.sensed_info, 1.0)
                expected = np.log1p(((prior + added) - prior) / prior).sum(axis=-1)
                got = sensed_update(belief.sensed_info, measured, sensor, var[..., None], mask=m)
                assert got.gains.tobytes() == expected.tobytes()
                assert got.info.tobytes() == (belief.sensed_info + added).tobytes()


def test_the_mean_absolute_error_equals_numpys_mean():
    from sim.landmark_task import mean_absolute_error

    rng = np.random.default_rng(16)
    for lead in [(), (3,), (2, 5)]:
        for n in (1, 3, 5, 12):
            landmarks = rng.normal(size=(*lead, n, 2)) * rng.uniform(0.01, 100.0)
            mean = rng.normal(size=(*lead, n, 2))
            got, expected = mean_absolute_error(landmarks, mean), np.abs(landmarks - mean).mean(axis=(-2, -1))
            assert type(got) is type(expected) and np.asarray(got).tobytes() == np.asarray(expected).tobytes()


def test_a_drawn_process_is_gauss_markov_path_and_its_end_the_last_row():
    from sim.mujoco.env import DrawnProcess
    from sim.mujoco.flight import gauss_markov_path

    rng = np.random.default_rng(17)
    for shape in [(2,), (3,), (), (2, 3)]:
        for k in (1, 10):
            start = rng.normal(size=shape)
            dt, tau, std = rng.uniform(0.0, 0.5), rng.uniform(0.1, 3.0), rng.uniform(0.0, 0.1)
            seed = int(rng.integers(2**31))
            drawn_rng, path_rng = np.random.default_rng(seed), np.random.default_rng(seed)
            drawn = DrawnProcess.draw(start, k, dt, tau, std, drawn_rng)
            path = gauss_markov_path(start, k, dt, tau, std, path_rng)
            assert drawn_rng.bit_generator.state == path_rng.bit_generator.state
            assert drawn.path().shape == path.shape and drawn.path().tobytes() == path.tobytes()
            assert drawn.end.shape == path[-1].shape and drawn.end.tobytes() == path[-1].tobytes()
