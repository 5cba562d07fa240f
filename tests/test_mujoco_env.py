"""LandmarkLocalizationMuJoCo-v0: API checks, determinism, sensing and resource use."""

import gc
import resource
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import sim
from sim.fov import in_fov
from sim.landmark_env import LandmarkLocalization2DEnv, make_task
from sim.mujoco import assets
from sim.mujoco.benchmark import bare_render_frames_per_s, benchmark_mujoco_env, render_share
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv as _Env
from sim.mujoco.fidelity import IDEAL_MEASUREMENT, FidelityConfig, with_depth_noise
from sim.mujoco.sensor import SensorChain, SensorReading


def LandmarkLocalizationMuJoCoEnv(**kwargs):
    return _Env(**{"fidelity": "ideal", **kwargs})


NO_NOISE = with_depth_noise(FidelityConfig.preset("ideal"), 0.0)
CENTRE_BOUND = 0.03
"""A detection's centre lies within 3 cm of the true landmark (depth noise 2 cm or none)."""


def rollout(env, seed, actions, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, info["measured"].copy(), info["estimates"].copy()))
        if terminated:
            break
    return out


def test_gymnasium_and_sb3_check_env_without_warnings():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(sim.ENV_ID_MUJOCO, render_mode="rgb_array")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)
        env.close()


def test_spaces_match_the_square_fov_2d_env():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3)
    flat = LandmarkLocalization2DEnv(n_landmarks=3, fov_shape="square", fov_size=2.0)
    assert env.observation_space == flat.observation_space
    assert env.action_space == flat.action_space
    assert env.task == flat.task
    env.close()
    with pytest.raises(ValueError, match="square"):
        LandmarkLocalizationMuJoCoEnv(task=make_task(3))


def test_seeded_determinism_with_depth_noise():
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 2))
    sensor = with_depth_noise(FidelityConfig.preset("ideal"), 0.05)
    runs = []
    for _ in range(2):
        env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=sensor)
        runs.append(rollout(env, 7, actions))
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for a, b in zip(runs[0][1:], runs[1][1:], strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]


def test_same_episode_as_2d_and_measurements_near_truth():
    # Landmarks placed on the path: start above landmark 0, then fly over 1; 2 stays far away.
    options = {"landmarks": [[0.0, 0.0], [3.0, 0.0], [9.0, 9.0]], "agent": [0.0, 0.0]}
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity=NO_NOISE)
    flat = LandmarkLocalization2DEnv(n_landmarks=3, fov_shape="square", fov_size=2.0)
    obs, _ = env.reset(seed=1, options=options)
    obs2d, _ = flat.reset(seed=1, options=options)
    np.testing.assert_array_equal(obs, obs2d)  # same initial estimates: the 2-D part of the episode is shared
    _, _, _, _, info = env.step([0.0, 0.0])
    assert info["measured"].tolist() == [True, False, False]
    assert np.linalg.norm(info["measurements"][0] - [0.0, 0.0]) < 0.03
    _, _, _, _, info = env.step([1.0, 0.0])
    assert info["measured"].tolist() == [False, True, False]
    assert np.linalg.norm(info["measurements"][1] - [3.0, 0.0]) < 0.03
    for key in ("pixel_counts", "truncated", "occluded", "meas_var", "landmarks", "estimates", "mae"):
        assert key in info
    # Landmark 1 shows the barrel (library order): its pixels are those of its 0.28 m lid at 0.88 m.
    assert info["pixel_counts"][1] == pytest.approx(footprint_pixels("barrel", env), rel=0.05)
    assert info["pixel_counts"][0] == 0 and info["pixel_counts"][2] == 0  # out of view now
    np.testing.assert_allclose(info["meas_var"], IDEAL_MEASUREMENT.variance(info["pixel_counts"], 0.0))
    # With a calibrated variance far below σ² the estimate jumps to the measurement.
    assert np.abs(info["estimates"][1] - [3.0, 0.0]).max() < 0.05
    env.close()


def polygon_area(radius, sections=24):
    return 0.5 * sections * radius**2 * np.sin(2 * np.pi / sections)


TOP_OUTLINES = {
    # object: (area of the outline seen from straight above, m², height of that outline, m)
    "crate": (0.54**2, 0.46),  # the lid
    "barrel": (polygon_area(0.28), 0.88),  # the chamfered lid's rim (24-sided revolve)
    "bucket": (polygon_area(0.27), 0.45),  # the rim
}


def footprint_pixels(name, env):
    """Pixels of a library object's top outline at nadir: its area over the pixel's ground size at its height."""
    area, height = TOP_OUTLINES[name]
    cam = env.scene_config.camera
    pixel = cam.ground_sample_distance * (cam.altitude - height) / cam.altitude
    return area / pixel**2


@pytest.mark.parametrize("name", sorted(TOP_OUTLINES))
def test_pixel_count_at_nadir_is_the_analytic_footprint(name):
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=1, objects=[name], fidelity=NO_NOISE)
    expected = footprint_pixels(name, env)
    for seed in range(3):  # random headings
        env.reset(seed=seed, options={"landmarks": [[0.0, 0.0]], "agent": [0.0, 0.0]})
        _, _, _, _, info = env.step([0.0, 0.0])
        assert info["measured"][0]
        assert info["pixel_counts"][0] == pytest.approx(expected, rel=0.1), (name, seed)
        np.testing.assert_allclose(info["measurements"][0], [0.0, 0.0], atol=1e-3)
    env.close()


def test_every_detection_is_near_its_landmark_over_random_episodes():
    rng = np.random.default_rng(5)
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=5, bound=3.0, fidelity="ideal")  # small area: many detections
    noise_std = env.fidelity.depth.constant_std
    detections = 0
    for episode in range(3):
        env.reset(seed=episode)
        for _ in range(env.task.horizon):
            _, _, terminated, _, info = env.step(rng.uniform(-1, 1, 2))
            measured = info["measured"]
            assert sorted(info["measurements"]) == np.flatnonzero(measured).tolist()
            for j, z in info["measurements"].items():
                assert np.linalg.norm(z - info["landmarks"][j]) < CENTRE_BOUND, (episode, j)
                assert info["pixel_counts"][j] >= env.fidelity.detection.min_pixels
                # seen from inside the footprint: the landmark is within the square plus an object's size
                assert np.abs(info["landmarks"][j] - env.agent).max() < env.scene_config.camera.footprint_half_side
            detections += int(measured.sum())
            var = IDEAL_MEASUREMENT.variance(info["pixel_counts"], noise_std)
            np.testing.assert_allclose(info["meas_var"], var)
    assert detections >= 10
    env.close()


def test_step_flies_then_senses_and_sense_never_moves_the_quadrotor():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=2, fidelity=NO_NOISE)
    env.reset(seed=0, options={"landmarks": [[0.0, 0.0], [9.0, 9.0]], "agent": [0.0, 0.0]})
    quad = env.model.body_mocapid[env.model.body(assets.QUADROTOR_BODY).id]
    env.step([1.0, 0.0])
    np.testing.assert_allclose(env.data.mocap_pos[quad], [3.0, 0.0, env.scene_config.camera.altitude])
    np.testing.assert_allclose(env.camera_pose().position[:2], [3.0, 0.0], atol=1e-9)
    before = env.data.mocap_pos[quad].copy()
    env.agent = np.array([-5.0, 5.0])  # the sensor hook must measure from where the quadrotor is
    measured = env._sense().measured
    np.testing.assert_array_equal(env.data.mocap_pos[quad], before)
    assert not measured.any()
    env.close()


def test_a_composed_sensor_replaces_the_rendered_one():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=2, fidelity=NO_NOISE)
    assert isinstance(env.sensor, SensorChain)
    calls = []

    class Recording:
        def __init__(self, inner):
            self.inner = inner

        def measure(self, data, *args):
            calls.append(data.mocap_pos[0].copy())
            return self.inner.measure(data, *args)

    env.sensor = Recording(env.sensor)
    env.reset(seed=0, options={"landmarks": [[0.0, 0.0], [9.0, 9.0]], "agent": [0.0, 0.0]})
    _, _, _, _, info = env.step([0.0, 0.0])
    assert len(calls) == 1 and info["measured"].tolist() == [True, False]
    assert isinstance(env.last_reading, SensorReading)
    env.close()


def test_last_sensor_images_is_none_until_the_first_step():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=2, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.last_sensor_images is None
    frame = env.render()
    assert env.last_sensor_images is None
    assert frame.std() > 0
    env.step([0.0, 0.0])
    depth, labels = env.last_sensor_images
    res = env.scene_config.camera.resolution
    assert depth.shape == labels.shape == (res, res)
    env.reset(seed=1)
    assert env.last_sensor_images is None
    env.close()


def test_landmarks_must_lie_on_the_ground_plane():
    ground = LandmarkLocalizationMuJoCoEnv(n_landmarks=1).scene_config.ground_half_size
    with pytest.raises(ValueError, match=rf"\[-{ground}, {ground}\]"):
        LandmarkLocalizationMuJoCoEnv(n_landmarks=2, bound=ground + 20)
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=2)
    # Off the ground is also outside the task's observation bounds; either check names the allowed range.
    with pytest.raises(ValueError, match=r"must lie in \[-\d+(\.0)?, \d+(\.0)?\]"):
        env.reset(seed=0, options={"landmarks": [[0.0, 0.0], [ground + 5.0, 0.0]]})
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0.0, 0.0])
    env.reset(seed=0, options={"landmarks": [[0.0, 0.0], [10.0, 0.0]]})
    env.close()


@pytest.mark.parametrize("objects", [["quadrotor"], ["crate", "teapot"], [], "teapot"])
def test_unknown_objects_name_the_library(objects):
    # One string is one catalog entry (a name, a file or a folder), never its characters.
    with pytest.raises(ValueError, match="crate"):
        LandmarkLocalizationMuJoCoEnv(n_landmarks=2, objects=objects)


def test_measured_set_matches_hard_fov_away_from_the_border():
    rng = np.random.default_rng(3)
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=5)
    agree = total = 0
    for episode in range(3):
        env.reset(seed=episode)
        for _ in range(env.task.horizon):
            _, _, terminated, _, info = env.step(rng.uniform(-1, 1, 2))
            q = np.abs(info["landmarks"] - env.agent).max(axis=1)
            clear = (q < 1.5) | (q > 2.5)  # well inside or well outside the footprint
            expected = in_fov(env.agent, info["landmarks"], env.task.sensor)
            agree += int((info["measured"][clear] == expected[clear]).sum())
            total += int(clear.sum())
    assert agree == total
    env.close()


def test_composite_render_and_substep_frames():
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, render_mode="rgb_array", capture_substeps=True)
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 10  # a scene, not a blank frame
    env.step([0.5, 0.5])
    frames = env.pop_substep_frames()
    assert len(frames) == env.scene_config.substeps - 1
    assert all(f.shape == frame.shape for f in frames)
    assert not np.array_equal(frames[0], frames[-1])  # the quadrotor moves between substeps
    assert env.pop_substep_frames() == []
    env.close()


def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


@pytest.mark.slow  # subprocesses or many envs, several seconds: the fast tier keeps its time budget
def test_creating_and_closing_envs_does_not_grow_memory():
    def cycle():
        env = LandmarkLocalizationMuJoCoEnv(n_landmarks=3)
        env.reset(seed=0)
        env.step([0.1, 0.1])
        env.close()

    for _ in range(3):  # warm-up: driver and allocator caches
        cycle()
    # A leaked context, scene or model costs megabytes every cycle, so it grows every block;
    # the allocator's noise is a step now and then (after a long test session it can reach
    # 10 MB in one block), so one quiet block is enough.
    grown = []
    for _ in range(3):
        gc.collect()
        before = rss_mb()
        for _ in range(10):
            cycle()
        gc.collect()
        grown.append(rss_mb() - before)
    assert min(grown) < 5, f"RSS grew {', '.join(f'{g:.1f}' for g in grown)} MB in each block of 10 create/close cycles"


def test_benchmark_function():
    steps_per_s = benchmark_mujoco_env(20)
    assert np.isfinite(steps_per_s) and 1 < steps_per_s < 1e5
    with pytest.raises(ValueError):
        benchmark_mujoco_env(0)


def test_bare_render_loop_and_the_share_outside_it():
    bare = bare_render_frames_per_s(5)
    assert set(bare) == {"depth_seg", "depth_seg_whole_ground", "rgb"}
    assert all(np.isfinite(v) and v > 0 for v in bare.values())
    # A step of 4 ms over a 1 ms depth pass (plus a 2 ms RGB pass for the RGB detector).
    share = render_share({"realistic": 250.0, "harsh": 250.0}, {"depth_seg": 1000.0, "rgb": 500.0})
    assert share["realistic"] == {"step_over_render": 4.0, "outside_render": 0.75}
    assert share["harsh"] == {"step_over_render": 1.33, "outside_render": 0.25}
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=2)
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="frames"):
            env.renderer.bare_render_seconds(env.data, env.sensor.camera_id, 100, 100, env.sensor.option, 0)
    finally:
        env.close()


@pytest.mark.parametrize("fidelity", ["realistic", "harsh"])
def test_the_sensor_floor_gives_the_images_of_the_whole_ground(fidelity):
    env = _Env(n_landmarks=5, fidelity=fidelity)
    sensor, res = env.sensor, env.scene_config.camera.resolution

    def both():
        whole = env.renderer.depth_and_segmentation(
            env.data, sensor.camera_id, res, res, sensor.option, sensor.geom_labels
        )
        return whole, sensor.images(env.data)

    try:
        rng = np.random.default_rng(0)
        env.reset(seed=1)
        for _ in range(env.task.horizon):
            env.step(rng.uniform(-1, 1, 2))
            assert sensor.sees_sensor_floor_only(env.data)
            (depth, labels), (floor_depth, floor_labels) = both()
            assert depth.tobytes() == floor_depth.tobytes() and labels.tobytes() == floor_labels.tobytes()
        # In its last inner cells and beyond them (where the pass falls back to the whole ground).
        reach = sensor.floor_reach
        for agent, inside in (([reach - 2.3, 2.0 - reach], True), ([reach - 1.0, 0.0], False)):
            env.data.mocap_pos[env.model.body_mocapid[env.model.body(assets.QUADROTOR_BODY).id]][:2] = agent
            mujoco.mj_forward(env.model, env.data)
            assert sensor.sees_sensor_floor_only(env.data) == inside
            (depth, labels), (floor_depth, floor_labels) = both()
            assert depth.tobytes() == floor_depth.tobytes() and labels.tobytes() == floor_labels.tobytes()
    finally:
        env.close()
