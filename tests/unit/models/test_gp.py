"""The Gaussian-process estimator: interpolation quality, fitted hyper-parameters, land, reset, batching."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sklearn")

from distpatrol.maps import random_lake
from distpatrol.models.gp import GPEstimator
from distpatrol.models.registry import make_estimator


def smooth(cells: np.ndarray) -> np.ndarray:
    return 0.5 + 0.3 * np.sin(cells[..., 0] / 4.0) * np.cos(cells[..., 1] / 5.0)


def _sample(lake, rng, b, k):
    cells = lake.water_cells[rng.integers(0, lake.n_water, size=(b, k))]
    return cells[..., 0], cells[..., 1], smooth(cells), np.ones((b, k), bool)


def test_interpolates_a_smooth_field_far_better_than_a_constant():
    lake = random_lake(3, (24, 24))
    rows, cols, values, valid = _sample(lake, np.random.default_rng(0), 1, 40)
    est = GPEstimator(lake.mask, 1)
    est.update(rows, cols, values, valid)
    out = est.predict()[0]
    truth = smooth(lake.water_cells)
    gp_rmse = np.sqrt(np.mean((out[lake.mask] - truth) ** 2))
    const_rmse = np.sqrt(np.mean((values.mean() - truth) ** 2))
    assert gp_rmse < 0.3 * const_rmse
    np.testing.assert_allclose(out[rows[0], cols[0]], values[0], atol=0.05)  # near-exact at the samples
    assert est.kernels[0].k2.length_scale != 1.0  # the length scale was fitted


def test_output_is_float32_in_unit_range_and_zero_on_land():
    lake = random_lake(5, (16, 18))
    est = GPEstimator(lake.mask, 2)
    assert est.predict().max() == 0.0  # no samples: the zero prior mean
    rng = np.random.default_rng(1)
    cells = lake.water_cells[rng.integers(0, lake.n_water, size=(2, 8))]
    est.update(cells[..., 0], cells[..., 1], rng.choice([0.0, 1.0], size=(2, 8)), np.ones((2, 8), bool))
    out = est.predict()
    assert out.dtype == np.float32 and out.shape == (2, 16, 18)
    assert out.min() >= 0.0 and out.max() <= 1.0
    assert np.all(out[:, ~lake.mask] == 0.0)


def test_lakes_are_independent_and_reset_forgets():
    lake = random_lake(7, (16, 16))
    rng = np.random.default_rng(2)
    rows, cols, values, valid = _sample(lake, rng, 2, 10)
    valid[1, 5:] = False
    both = GPEstimator(lake.mask, 2)
    both.update(rows, cols, values, valid)
    alone = GPEstimator(lake.mask, 1)
    alone.update(rows[1:, :5], cols[1:, :5], values[1:, :5], valid[1:, :5])
    np.testing.assert_allclose(both.predict()[1], alone.predict()[0], atol=1e-6)
    assert not np.allclose(both.predict()[0], both.predict()[1])
    kept = both.predict()[1].copy()
    both.reset(np.array([0]))
    assert both.predict()[0].max() == 0.0 and both.kernels[0] is None
    np.testing.assert_array_equal(both.predict()[1], kept)


def test_registry_passes_alpha():
    est = make_estimator("gp", np.ones((4, 4), bool), 1, gp_alpha=0.01)
    assert isinstance(est, GPEstimator) and est.alpha == 0.01
