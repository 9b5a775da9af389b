"""Tests specific to the Shekel benchmark: peak counts, the domain's axes, drift."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.benchmarks import ShekelGroundTruth


def test_peak_counts_cover_one_to_max_peaks():
    truth = ShekelGroundTruth(np.ones((12, 15), bool), 60, max_peaks=4)
    truth.reset(np.arange(60), np.arange(60))
    assert set(truth.peak_counts.tolist()) == {1, 2, 3, 4}


def test_domain_keeps_square_cells_on_a_wide_map():
    truth = ShekelGroundTruth(np.ones((10, 30), bool), 50)
    truth.reset(np.arange(50), np.arange(50))
    np.testing.assert_allclose(truth.extent, [10.0, 30.0])
    centres = truth.peak_centres[np.arange(6) < truth.peak_counts[:, None]]
    assert (centres >= 0).all() and (centres < truth.extent).all()
    assert centres[:, 1].max() > 20.0


@pytest.mark.parametrize("shape", [(10, 30), (30, 10), (57, 60)])
def test_single_peak_sits_in_the_cell_under_its_centre(shape):
    truth = ShekelGroundTruth(np.ones(shape, bool), 20, max_peaks=1)
    truth.reset(np.arange(20), np.arange(20))
    unit = 10.0 / shape[0]
    for b in range(20):
        expected = np.floor(truth.peak_centres[b, 0] / unit).astype(int)
        assert np.unravel_index(truth.field[b].argmax(), shape) == tuple(expected)


def test_dynamic_peaks_drift_at_speed_and_stay_in_the_domain():
    truth = ShekelGroundTruth(np.ones((20, 20), bool), 8, dynamic=True, speed=0.05)
    truth.reset(np.arange(8), np.arange(8))
    start = truth.peak_centres
    truth.step()
    active = np.arange(6) < truth.peak_counts[:, None]
    step = np.linalg.norm(truth.peak_centres - start, axis=2)[active]
    assert np.median(step) == pytest.approx(0.05)
    for _ in range(500):
        truth.step()
    centres = truth.peak_centres[active]
    assert (centres >= 0).all() and (centres <= truth.extent).all()


def test_invalid_parameters():
    with pytest.raises(ValueError, match="max_peaks"):
        ShekelGroundTruth(np.ones((5, 5), bool), 1, max_peaks=0)
    with pytest.raises(ValueError, match="width_range"):
        ShekelGroundTruth(np.ones((5, 5), bool), 1, width_range=(0.0, 1.0))


@pytest.mark.paper
def test_mean_over_water_is_near_the_authors_value(ypacarai):
    truth = ShekelGroundTruth(ypacarai, 100)
    truth.reset(np.arange(100), np.arange(100))
    means = truth.field[:, ypacarai].mean(axis=1)
    assert 0.12 < means.mean() < 0.30
