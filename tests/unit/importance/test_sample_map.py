"""SampleMap: the one definition of the VAE-UNet's input, shared by the dataset and the estimator."""

from __future__ import annotations

import numpy as np

from distpatrol.models.sample_map import SampleMap
from distpatrol.models.vae_unet import VAEUNet, VAEUNetEstimator


def _samples():
    rows = np.array([[3, 3, 0], [5, 5, 5]])
    cols = np.array([[4, 4, 2], [6, 6, 6]])
    values = np.array([[0.9, 0.2, 0.5], [0.1, 0.3, 0.4]])
    valid = np.array([[True, True, True], [True, False, True]])
    return rows, cols, values, valid


def test_latest_value_wins_land_is_ignored_and_reset_forgets():
    mask = np.ones((8, 8), bool)
    mask[0, :] = False
    maps = SampleMap(mask, 2)
    maps.update(*_samples())
    obs = maps.observation()
    assert obs.shape == (2, 2, 8, 8) and obs.dtype == np.float32
    assert obs[0, 1, 3, 4] == np.float32(0.2) and obs[1, 1, 5, 6] == np.float32(0.4)
    assert obs[0, :, 0, 2].tolist() == [0.0, 0.0]  # a sample on land marks nothing, in either channel
    assert obs[0, 0].sum() == 1.0 and obs[1, 0].sum() == 1.0
    maps.reset(np.array([1]))
    assert maps.observation()[1].max() == 0.0 and maps.observation()[0, 0, 3, 4] == 1.0


def test_the_estimator_feeds_the_network_exactly_what_sample_map_builds():
    rng = np.random.default_rng(0)
    mask = rng.random((12, 16)) < 0.8
    maps, est = SampleMap(mask, 3), VAEUNetEstimator(VAEUNet(width=4), mask, 3)
    for _ in range(5):
        rows, cols = rng.integers(0, 12, (3, 6)), rng.integers(0, 16, (3, 6))
        values, valid = rng.random((3, 6)), rng.random((3, 6)) < 0.7
        for target in (maps, est):
            target.update(rows, cols, values, valid)
    np.testing.assert_array_equal(est.observation(), maps.observation())
    np.testing.assert_array_equal(est.visited, maps.visited)
