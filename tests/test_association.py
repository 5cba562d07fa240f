"""Association without ids: the landmark-and-bias tracker and the likelihood-weighted joint assignment."""

import itertools
import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from perception.association import (
    AssociationConfig,
    BiasTracker,
    LandmarkPrediction,
    Lookalikes,
    associate,
    association_probabilities,
    clutter_log_excess,
)
from perception.camera import CameraPose, intrinsics_from_fovy, project
from perception.rgb_detector import RGBDetectorConfig, expected_chromaticity, ground_points
from sim.mujoco.flight import NADIR_CAMERA

OPEN = AssociationConfig(individual_probability=1 - 1e-12, joint_probability=1 - 1e-12)
"""Gates so wide that every assignment is weighed (the brute-force reference weighs them all)."""


def _brute_force(points, var, prediction, config, clutter=None):
    """Every partial one-to-one assignment, its density from scipy, normalized; pair probabilities (m, n).

    ``clutter``: each blob's clutter density (m,) (default: ``config.clutter_density`` for all).
    """
    m, n = len(points), len(prediction.mean)
    clutter = np.full(m, config.clutter_density) if clutter is None else np.asarray(clutter)
    weights, hyps = [], []
    for chosen in itertools.product(range(-1, n), repeat=m):
        used = [j for j in chosen if j >= 0]
        if len(used) != len(set(used)):
            continue
        pairs = [(i, j) for i, j in enumerate(chosen) if j >= 0]
        explained = {i for i, _ in pairs}
        w = np.prod([clutter[i] for i in range(m) if i not in explained])
        if pairs:
            bs, js = [b for b, _ in pairs], [j for _, j in pairs]
            cov = prediction.cov[np.ix_(js, js)] + np.diag(np.full(len(js), var))
            nu = points[bs] - prediction.mean[js]
            w *= multivariate_normal(np.zeros(len(js)), cov).pdf(nu[:, 0])
            w *= multivariate_normal(np.zeros(len(js)), cov).pdf(nu[:, 1])
        weights.append(w)
        hyps.append(pairs)
    weights = np.array(weights) / np.sum(weights)
    prob = np.zeros((m, n))
    for w, pairs in zip(weights, hyps, strict=True):
        for i, j in pairs:
            prob[i, j] += w
    return prob


def test_probabilities_match_a_brute_force_sum_over_assignments():
    rng = np.random.default_rng(0)
    for _ in range(5):
        n, m = 3, 3
        mean = rng.uniform(-2, 2, (n, 2))
        prediction = LandmarkPrediction.independent(mean, rng.uniform(0.2, 0.6, n), bias_std=0.8)
        points = mean[rng.permutation(n)[:m]] + rng.normal(0, 0.5, (m, 2))
        got = association_probabilities(points, 0.04, prediction, OPEN)
        assert np.allclose(got, _brute_force(points, 0.04, prediction, OPEN), atol=1e-9)
        assert np.all(got.sum(axis=1) <= 1 + 1e-12) and np.all(got.sum(axis=0) <= 1 + 1e-12)


def test_lookalikes_weigh_each_blob_with_its_own_clutter_density():
    # Declared look-alikes without colours add their density to every blob's clutter (brute force per blob).
    rng = np.random.default_rng(2)
    mean = rng.uniform(-2, 2, (3, 2))
    prediction = LandmarkPrediction.independent(mean, 0.4, bias_std=0.8)
    points = mean + rng.normal(0, 0.5, (3, 2))
    lookalikes = prediction._replace(lookalikes=Lookalikes(np.array([0.02, 0.05])))
    got = association_probabilities(points, 0.04, lookalikes, OPEN)
    assert np.allclose(got, _brute_force(points, 0.04, prediction, OPEN, np.full(3, 0.01 + 0.07)), atol=1e-9)
    assert not np.allclose(got, association_probabilities(points, 0.04, prediction, OPEN))


def test_copies_of_a_landmark_raise_the_clutter_of_its_colour_and_reject_an_ambiguous_blob():
    # One landmark under an unknown 1.27 m bias; a blob of its colour 2.4 m from where it is expected.
    config = AssociationConfig()
    colour = np.array([[0.45, 0.33]])
    prediction = LandmarkPrediction.independent(np.zeros((1, 2)), 0.5, bias_std=1.27)._replace(chroma=colour)
    blob = np.array([[2.4, 0.0]])
    copy = Lookalikes(np.array([1.0 / 400.0]), colour)  # one copy in a 20 m square
    other = Lookalikes(np.array([1.0 / 400.0]), np.array([[0.25, 0.45]]))
    excess = clutter_log_excess(config, copy, 2, np.array([colour[0], [0.25, 0.45]]))
    assert excess[0] > 1.0 and excess[1] < 1e-5  # a blob of the copy's colour, and one of another colour
    assert clutter_log_excess(config, other, 1, colour)[0] < 1e-5
    assert list(associate(blob, 0.04, prediction, config, colour)) == [0]
    assert list(associate(blob, 0.04, prediction._replace(lookalikes=other), config, colour)) == [0]
    assert list(associate(blob, 0.04, prediction._replace(lookalikes=copy), config, colour)) == [-1]
    # near the prediction the blob is still most probably the landmark
    near = np.array([[0.5, 0.0]])
    assert list(associate(near, 0.04, prediction._replace(lookalikes=copy), config, colour)) == [0]


def test_a_shared_bias_keeps_the_view_together():
    # Two landmarks 2 m apart, seen shifted together by 1.2 m: without the shared bias the first blob
    # looks like the second landmark; with it the consistent pairing wins.
    mean = np.array([[0.0, 0.0], [2.0, 0.0]])
    points = mean + [1.2, 0.0]
    config = AssociationConfig()
    independent = LandmarkPrediction.independent(mean, np.sqrt(0.3**2 + 1.2**2))
    assert list(associate(points, 0.04, independent, config)) != [0, 1]
    shared = LandmarkPrediction.independent(mean, 0.3, bias_std=1.2)
    assert list(associate(points, 0.04, shared, config)) == [0, 1]


def test_an_ambiguous_blob_is_left_out_unless_its_colour_decides():
    mean = np.array([[-0.5, 0.0], [0.5, 0.0]])
    prediction = LandmarkPrediction.independent(mean, 0.5, bias_std=1.0)
    blob = np.array([[0.0, 0.1]])
    config = AssociationConfig()
    assert list(associate(blob, 0.04, prediction, config)) == [-1]
    coloured = prediction._replace(chroma=np.array([[0.5, 0.33], [0.15, 0.3]]))
    assert list(associate(blob, 0.04, coloured, config, np.array([[0.16, 0.30]]))) == [1]
    # a blob of neither colour is no landmark
    assert list(associate(blob, 0.04, coloured, config, np.array([[0.33, 0.6]]))) == [-1]


def test_gates_and_empty_inputs():
    prediction = LandmarkPrediction.independent(np.array([[0.0, 0.0]]), 0.1)
    config = AssociationConfig()
    assert list(associate(np.array([[3.0, 0.0]]), 0.01, prediction, config)) == [-1]  # 3 m at σ ≈ 0.14 m
    assert list(associate(np.array([[0.05, 0.0]]), 0.01, prediction, config)) == [0]
    assert associate(np.empty((0, 2)), 0.01, prediction, config).shape == (0,)
    none = LandmarkPrediction.independent(np.empty((0, 2)), 0.1)
    assert list(associate(np.array([[0.0, 0.0]]), 0.01, none, config)) == [-1]
    assert list(associate(np.array([[np.nan, np.nan]]), 0.01, prediction, config)) == [-1]


def test_tracker_equals_the_batch_solution():
    rng = np.random.default_rng(1)
    n = 4
    prior = rng.uniform(-3, 3, (n, 2))
    tracker = BiasTracker(prior, 0.25, bias_std=1.3, bias_tau=math.inf)
    rows, zs, vs = [], [], []
    for _ in range(6):
        ids = rng.choice(n, size=rng.integers(1, 3), replace=False)
        z = rng.normal(0, 2, (len(ids), 2))
        v = rng.uniform(0.01, 0.1, len(ids))
        tracker.update(ids, z, v)
        for j, zz, vv in zip(ids, z, v, strict=True):
            h = np.zeros(n + 1)
            h[j] = h[n] = 1.0
            rows.append(h), zs.append(zz), vs.append(vv)
    h, z, w = np.array(rows), np.array(zs), 1.0 / np.array(vs)
    prior_info = np.diag([1 / 0.25] * n + [1 / 1.3**2])
    info = prior_info + h.T @ (w[:, None] * h)
    prior_mean = np.vstack([prior, [0.0, 0.0]])
    mean = np.linalg.solve(info, prior_info @ prior_mean + h.T @ (w[:, None] * z))
    assert np.allclose(tracker.cov, np.linalg.inv(info), atol=1e-10)
    assert np.allclose(tracker.mean, mean, atol=1e-9)
    pred = tracker.prediction()
    assert np.allclose(pred.mean, mean[:n] + mean[n])
    full = np.linalg.inv(info)
    sel = np.hstack([np.eye(n), np.ones((n, 1))])
    assert np.allclose(pred.cov, sel @ full @ sel.T)


def test_tracker_bias_forgets_at_its_correlation_time():
    tracker = BiasTracker(np.zeros((2, 2)), 0.25, bias_std=1.0, bias_tau=10.0)
    tracker.update(np.array([0, 1]), np.array([[0.8, 0.0], [0.8, 0.0]]), 0.01)
    before = tracker.cov[2, 2]
    assert before < 0.2 and tracker.mean[2, 0] > 0.3
    tracker.predict(0.0)
    assert tracker.cov[2, 2] == pytest.approx(before)
    tracker.predict(10.0)
    phi = math.exp(-1.0)
    assert tracker.cov[2, 2] == pytest.approx(phi**2 * before + 1 - phi**2)
    for _ in range(50):
        tracker.predict(10.0)
    assert tracker.cov[2, 2] == pytest.approx(1.0, abs=1e-6) and abs(tracker.mean[2, 0]) < 1e-6


def test_ground_points_invert_the_projection():
    intr = intrinsics_from_fovy(40.0, 100, 100)
    tilt = np.radians(8.0)
    rot = NADIR_CAMERA @ np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    pose = CameraPose(np.array([0.3, -0.2, 6.0]), rot)
    truth = np.random.default_rng(2).uniform(-1.5, 1.5, (20, 2))
    uv, _ = project(np.c_[truth, np.zeros(20)], intr, pose)
    assert np.allclose(ground_points(uv, intr, pose), truth, atol=1e-9)
    up = CameraPose(np.array([0.0, 0.0, 6.0]), -NADIR_CAMERA)  # looking up: its rays never meet the ground
    assert np.isnan(ground_points(np.array([[50.0, 50.0]]), intr, up)).all()


def test_expected_chromaticity_desaturates_towards_grey():
    cfg = RGBDetectorConfig(rendered_saturation=0.5)
    got = expected_chromaticity(np.array([[1.0, 0.0, 0.0, 1.0], [0.2, 0.2, 0.2, 1.0]]), cfg)
    assert np.allclose(got, [[1 / 3 + 0.5 * (2 / 3), 1 / 3 - 0.5 / 3], [1 / 3, 1 / 3]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"centroid_std": 0.0}, "centroid_std"),
        ({"min_probability": 1.0}, "min_probability"),
        ({"clutter_density": -1.0}, "clutter_density"),
        ({"max_hypotheses": 0}, "max_hypotheses"),
        ({"chroma_std": float("nan")}, "chroma_std"),
    ],
)
def test_bad_association_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AssociationConfig(**kwargs)
