"""The MuJoCo env beside its 2-D twin: the estimated pose, the shared pose process, planners, the NEES."""

import numpy as np
import pytest

from policies.checkpoints import load_policy
from policies.episodes import PRETRAINED_DIR, EpisodeSet
from policies.experiments import transfer
from policies.rollouts import model_actor
from sim.fov import body_frame, sdf_square
from sim.landmark_env import LandmarkLocalization2DEnv
from sim.mujoco.consistency import nees_interval
from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv
from sim.mujoco.fidelity import FidelityConfig
from sim.sensor_model import load_calibration

SQUARE = {"fov_shape": "square", "fov_size": 2.0}
LAYOUT = {"landmarks": [[1.0, 1.0], [-2.0, 0.5], [3.0, -3.0]], "agent": [0.0, 0.0]}


def test_mujoco_harsh_observes_its_estimated_pose_and_shares_the_twins_pose_path():
    mj = LandmarkLocalizationMuJoCoEnv(n_landmarks=3, fidelity="harsh")
    twin = LandmarkLocalization2DEnv(n_landmarks=3, sensor_model="harsh", **SQUARE)
    try:
        obs_m, _ = mj.reset(seed=5, options=LAYOUT)
        obs_t, _ = twin.reset(seed=5, options=LAYOUT)
        np.testing.assert_allclose(mj.pose_error, twin.pose_error)
        assert np.linalg.norm(mj.pose_error[:2]) > 0.05  # standard GNSS: metres, not zero
        for action in ([1.0, 0.5], [-0.5, 0.0], [0.2, -1.0]):
            obs_m, _, _, _, info = mj.step(action)
            obs_t, *_ = twin.step(action)
            np.testing.assert_allclose(obs_m[:2], info["agent"] + mj.pose_error[:2], atol=1e-5)
            np.testing.assert_allclose(mj.pose_error, twin.pose_error, atol=1e-9)  # same draws, same flight times
    finally:
        mj.close()


@pytest.mark.parametrize("method", ["greedy", "random", "icr", "oracle"])
def test_planners_run_through_mujoco_and_the_twin(method):
    es = EpisodeSet(3, 8, 8.0, [LAYOUT])
    task = transfer.transfer_task(es)
    job = transfer.TransferJob(es, task, {})
    for env in ("twin", "mujoco"):
        results, nees, _ = transfer.run_side(job, method, env, "realistic")
        assert len(results) == 1 and len(results[0].trajectory) == task.horizon + 1
        assert results[0].sensed_info is not None and results[0].measurements_in_fov <= results[0].measurements
        assert (len(nees) == 1) == (env == "mujoco")


def test_twin_detection_rule_against_renderer_samples():
    """Detections of a fresh MuJoCo flight agree with the committed twin's rule where it is sure."""
    cal = load_calibration("realistic")
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=5, fidelity="realistic")
    inside, inside_hits, beyond = 0, 0, 0
    reported, predicted = [], []
    actor = model_actor(load_policy(PRETRAINED_DIR / "ppo-att-square" / "n5" / "seed0" / "model.zip"))
    try:
        for seed in range(3):
            obs, _ = env.reset(seed=900 + seed)
            for _ in range(env.task.horizon):
                obs, _, _, _, info = env.step(actor(np.asarray(obs)[None])[0])
                d = sdf_square(body_frame(info["agent"], env.landmarks), 2.0)
                sure = d < -0.6
                inside += int(sure.sum())
                inside_hits += int(info["measured"][sure].sum())
                beyond += int(info["measured"][d > cal.edges[-1]].sum())
                b = np.clip(np.searchsorted(cal.edges, d, side="right") - 1, 0, len(cal.edges) - 2)
                hit = info["measured"] & (d < cal.edges[-1])
                reported += list(1.0 / env.last_reading.image_variance[hit])
                predicted += list(1.0 / cal.image_var[np.arange(5)[hit] % len(cal.objects), b[hit]])
    finally:
        env.close()
    bins = np.searchsorted(cal.edges, -0.6, side="right") - 1
    assert inside > 10 and beyond == 0
    assert inside_hits / inside == pytest.approx(cal.detect[:, :bins].mean(), abs=0.15)
    # The information the chain's V gives a detection, on average, is the twin's for those bins.
    assert np.mean(predicted) == pytest.approx(np.mean(reported), rel=0.25)


def image_nees(preset: str, scales: tuple[float, ...], episodes: int = 12) -> dict[float, tuple[float, float, float]]:
    """Mean image NEES (and its 95 % interval) of ppo-att-square at 3 landmarks with the preset's V scaled."""
    task = transfer.transfer_task(EpisodeSet(3, 8, 8.0, [LAYOUT]))
    actor = model_actor(load_policy(PRETRAINED_DIR / "ppo-att-square" / "n3" / "seed0" / "model.zip"))
    means = {}
    for scale in scales:
        fidelity = FidelityConfig(**{**FidelityConfig.preset(preset).__dict__, "variance_scale": scale})
        env = LandmarkLocalizationMuJoCoEnv(task=task, fidelity=fidelity)
        values = []
        try:
            for seed in range(episodes):
                obs, _ = env.reset(seed=700 + seed)
                done = False
                while not done:
                    obs, _, terminated, truncated, _ = env.step(actor(np.asarray(obs)[None])[0])
                    done = terminated or truncated
                values.append(env.image_consistency.nees(env.landmarks))
        finally:
            env.close()
        values = np.concatenate(values)
        low, high = nees_interval(len(values))
        means[scale] = (float(values.mean()), low, high)
    return means


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["ideal", "realistic", "harsh"])
def test_nees_leaves_its_interval_when_v_is_wrong(preset):
    """The posterior that judges the image V (pose bias known): inside with the preset's V, out with V × 0.25 or × 4."""
    means = image_nees(preset, (0.25, 1.0, 4.0))
    assert means[1.0][1] <= means[1.0][0] <= means[1.0][2], means
    assert means[0.25][0] > means[0.25][2], means  # V too small: overconfident
    assert means[4.0][0] < means[4.0][1], means  # V too large: underconfident


@pytest.mark.slow
def test_the_paper_presets_v_overstates_its_error():
    """The paper's σ = 0.5 m against the centres its Unity sensor measures: the NEES says V is far too large."""
    (mean, low, _high), *_ = image_nees("paper", (1.0,)).values()
    assert mean < low


def test_mujoco_exploration_observes_its_estimated_pose():
    from sim.mujoco.exploration_env import JointExplorationMuJoCoEnv

    env = JointExplorationMuJoCoEnv(fidelity="harsh", rho=0.2)
    try:
        obs, info = env.reset(seed=2)
        np.testing.assert_allclose(obs["landmarks"][:2], info["agent"] + env.pose_error[:2], atol=1e-5)
        obs, _, _, _, info = env.step(np.array([0.5, -0.5]))
        np.testing.assert_allclose(info["estimated_agent"], info["agent"] + env.pose_error[:2])
        np.testing.assert_allclose(obs["landmarks"][:2], info["estimated_agent"], atol=1e-5)
        np.testing.assert_allclose(env.trajectory[-1], info["agent"])
    finally:
        env.close()


def test_false_associations_count_detections_made_of_other_pixels():
    from sim.mujoco.sensor import false_associations

    truth = np.full((4, 4), -1)
    truth[:2, :2], truth[2:, 2:] = 0, 1
    seen = truth.copy()
    seen[2:, 2:] = 2  # landmark 2's detection is landmark 1's pixels
    seen[0, 3] = 1  # landmark 1's detection is one pixel of ground
    np.testing.assert_array_equal(false_associations(np.array([True, True, True]), seen, truth), [False, True, True])
    assert not false_associations(np.array([True, False, False]), truth, truth).any()


def test_the_mujoco_exploration_env_is_registered():
    import gymnasium as gym

    env = gym.make("JointExplorationMuJoCo-v0", fidelity="ideal", rho=0.2)
    try:
        obs, _ = env.reset(seed=0)
        assert env.spec.max_episode_steps == env.unwrapped.config.horizon
        assert set(obs) >= {"landmarks", "map"}
        env.step(np.zeros(2))
    finally:
        env.close()
