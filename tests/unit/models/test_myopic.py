"""The Myopic estimator against a sample-by-sample reference."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from distpatrol.maps import random_lake
from distpatrol.models.myopic import MyopicEstimator


def naive_myopic(mask, samples, radius):
    """Paint each sample's truncated-distance disc in time order, then re-stamp every sampled cell."""
    est = np.zeros(mask.shape)
    measured = {}
    h, w = mask.shape
    for r, c, v in samples:
        for rr in range(h):
            for cc in range(w):
                if mask[rr, cc] and np.floor(np.hypot(rr - r, cc - c)) <= radius:
                    est[rr, cc] = v
        measured[(r, c)] = v
        for (rr, cc), vv in measured.items():
            est[rr, cc] = vv
    return est


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 5000), radius=st.sampled_from([0.0, 1.0, 1.5, 2.0, 3.0]), steps=st.integers(1, 4))
def test_matches_sample_by_sample_reference(seed, radius, steps):
    lake = random_lake(seed, (14, 16))
    rng = np.random.default_rng(seed)
    est = MyopicEstimator(lake.mask, 2, radius=radius)
    history = [[], []]
    for _ in range(steps):
        k = 5
        cells = lake.water_cells[rng.integers(0, lake.n_water, size=(2, k))]  # repeats happen
        values = rng.random((2, k))
        valid = rng.random((2, k)) < 0.8
        est.update(cells[..., 0], cells[..., 1], values, valid)
        for b in range(2):
            history[b] += [(cells[b, j, 0], cells[b, j, 1], values[b, j]) for j in range(k) if valid[b, j]]
    for b in range(2):
        np.testing.assert_allclose(est.predict()[b], naive_myopic(lake.mask, history[b], radius), rtol=1e-6)


def test_reset_forgets_only_given_lakes():
    mask = np.ones((6, 6), dtype=bool)
    est = MyopicEstimator(mask, 2, radius=1.0)
    est.update(np.array([[2], [3]]), np.array([[2], [3]]), np.array([[0.5], [0.8]]), np.ones((2, 1), bool))
    est.reset(np.array([0]))
    assert est.predict()[0].max() == 0.0 and est.predict()[1].max() == np.float32(0.8)
    est.update(np.array([[1], [0]]), np.array([[1], [0]]), np.array([[0.3], [0.0]]), np.array([[True], [False]]))
    assert est.predict()[0, 2, 2] == np.float32(0.3) and est.predict()[0, 4, 4] == 0.0


def test_radius_two_paints_a_five_by_five_square():
    mask = np.ones((9, 9), dtype=bool)
    est = MyopicEstimator(mask, 1, radius=2.0)
    est.update(np.array([[4]]), np.array([[4]]), np.array([[1.0]]), np.ones((1, 1), bool))
    assert (est.predict()[0] > 0).sum() == 25
