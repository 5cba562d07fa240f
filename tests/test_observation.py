import numpy as np
import pytest
import torch

from sim import observation as layout


def brute_force_build(agent, info, mean):
    row = list(agent)
    for y in info:
        row += [y[0], y[1]]
    for m in mean:
        row += [m[0], m[1]]
    return np.array(row, np.float32)


def test_build_matches_the_documented_order():
    rng = np.random.default_rng(0)
    agent, info, mean = rng.normal(size=2), rng.uniform(0.5, 9, (3, 2)), rng.normal(size=(3, 2))
    obs = layout.build(agent, info, mean)
    np.testing.assert_array_equal(obs, brute_force_build(agent, info, mean))
    assert obs.shape == (layout.observation_size(3),)
    assert obs[layout.info_slice(3)].tolist() == info.astype(np.float32).ravel().tolist()
    assert obs[layout.mean_slice(3)].tolist() == mean.astype(np.float32).ravel().tolist()


@pytest.mark.parametrize("as_torch", [False, True])
def test_split_inverts_build_for_numpy_and_torch(as_torch):
    rng = np.random.default_rng(1)
    agent, info, mean = rng.normal(size=(4, 2)), rng.uniform(0.5, 9, (4, 5, 2)), rng.normal(size=(4, 5, 2))
    obs = layout.build(agent, info, mean)
    parts = layout.split(torch.from_numpy(obs) if as_torch else obs)
    for got, want in zip(parts, (agent, info, mean), strict=True):
        np.testing.assert_allclose(np.asarray(got), want.astype(np.float32))


def test_pad_keeps_real_slots_and_masks_the_rest():
    rng = np.random.default_rng(2)
    info = rng.uniform(0.5, 9, (2, 3, 2))
    obs = layout.build(rng.normal(size=(2, 2)), info, rng.normal(size=(2, 3, 2)))
    padded = layout.pad(obs, 5)
    parts = layout.split(padded)
    np.testing.assert_array_equal(layout.split(obs).info, parts.info[:, :3])
    assert np.all(parts.info[:, 3:] == 0) and np.all(parts.mean[:, 3:] == 0)
    assert layout.padding_mask(parts.info).tolist() == [[True] * 3 + [False] * 2] * 2
    with pytest.raises(ValueError, match="cannot pad"):
        layout.pad(padded, 3)


@pytest.mark.parametrize("dim", [0, 5, 7, 9])
def test_bad_sizes_are_refused(dim):
    with pytest.raises(ValueError, match="2 \\+ 4n"):
        layout.landmark_count(dim)
