"""The radial kNN estimator against hand-computed inverse-distance means and scikit-learn's regressor."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.maps import random_lake
from distpatrol.models.knn import RadialKNNEstimator
from distpatrol.models.registry import make_estimator


def _feed(est, samples):
    """Update lake 0 of a 1-lake estimator with [(row, col, value), ...] in one step."""
    s = np.array(samples, dtype=float)
    est.update(s[None, :, 0].astype(int), s[None, :, 1].astype(int), s[None, :, 2], np.ones((1, len(s)), bool))


def test_exact_at_sampled_cells_and_idw_elsewhere():
    est = RadialKNNEstimator(np.ones((10, 10), bool), 1, radius=3.0)
    _feed(est, [(2, 2, 0.2), (2, 4, 0.6), (5, 2, 1.0), (9, 9, 0.7)])
    out = est.predict()[0]
    assert out.dtype == np.float32
    for r, c, v in [(2, 2, 0.2), (2, 4, 0.6), (5, 2, 1.0), (9, 9, 0.7)]:
        assert out[r, c] == pytest.approx(v)
    # (3, 3): two samples at sqrt(2), one at sqrt(5); (9, 9) is sqrt(72) away, outside the radius
    w = np.array([1 / np.sqrt(2), 1 / np.sqrt(2), 1 / np.sqrt(5)])
    assert out[3, 3] == pytest.approx(float(w @ [0.2, 0.6, 1.0] / w.sum()), rel=1e-6)
    # the radius is inclusive: (2, 7) is exactly 3 from (2, 4) and farther from every other sample
    assert out[2, 7] == pytest.approx(0.6)
    assert out[0, 9] == 0.0  # nothing within 3 cells


def test_repeated_samples_count_twice():
    est = RadialKNNEstimator(np.ones((8, 8), bool), 1, radius=3.0)
    _feed(est, [(3, 3, 0.2), (3, 5, 0.8)])
    _feed(est, [(3, 3, 0.4)])
    out = est.predict()[0]
    assert out[3, 3] == pytest.approx(0.3)  # the mean of the cell's own samples
    assert out[3, 4] == pytest.approx((0.2 + 0.4 + 0.8) / 3)  # all three at distance 1


def test_land_is_zero_even_next_to_samples():
    mask = np.ones((6, 6), bool)
    mask[:, 3] = False
    est = RadialKNNEstimator(mask, 1, radius=3.0)
    _feed(est, [(2, 2, 0.9)])
    out = est.predict()[0]
    assert np.all(out[:, 3] == 0.0) and out[2, 4] == pytest.approx(0.9)


def test_reset_forgets_only_given_lakes_and_invalid_samples_are_ignored():
    est = RadialKNNEstimator(np.ones((6, 6), bool), 2, radius=2.0)
    est.update(np.array([[1, 4], [2, 0]]), np.array([[1, 4], [2, 0]]), np.array([[0.5, 0.9], [0.8, 0.1]]),
               np.array([[True, False], [True, True]]))
    assert est.predict()[0, 4, 4] == 0.0 and est.predict()[0, 1, 2] == pytest.approx(0.5)
    est.reset(np.array([0]))
    assert est.predict()[0].max() == 0.0 and est.predict()[1, 2, 2] == pytest.approx(0.8)


@pytest.mark.filterwarnings("ignore:One or more samples have no neighbors")
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_scikit_learn_radius_neighbours(seed):
    neighbors = pytest.importorskip("sklearn.neighbors")
    lake = random_lake(seed, (20, 24))
    rng = np.random.default_rng(seed)
    est = RadialKNNEstimator(lake.mask, 2, radius=3.0)
    history = [[], []]
    for _ in range(3):
        cells = lake.water_cells[rng.integers(0, lake.n_water, size=(2, 6))]  # repeats happen
        values = rng.random((2, 6))
        valid = rng.random((2, 6)) < 0.8
        est.update(cells[..., 0], cells[..., 1], values, valid)
        for b in range(2):
            history[b] += [(*cells[b, j], values[b, j]) for j in range(6) if valid[b, j]]
    for b in range(2):
        s = np.array(history[b])
        reg = neighbors.RadiusNeighborsRegressor(radius=3.0, weights="distance").fit(s[:, :2], s[:, 2])
        ref = np.zeros(lake.mask.shape)
        ref[lake.mask] = np.nan_to_num(reg.predict(lake.water_cells.astype(float)), nan=0.0)
        np.testing.assert_allclose(est.predict()[b], ref, rtol=1e-5, atol=1e-7)


def test_registry_builds_it_with_the_authors_radius():
    est = make_estimator("rknn", np.ones((4, 4), bool), 3)
    assert isinstance(est, RadialKNNEstimator) and est.radius == 3.0 and est.predict().shape == (3, 4, 4)
