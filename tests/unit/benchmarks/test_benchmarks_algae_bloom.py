"""Tests specific to the algae-bloom benchmark: blooms, particles kept on water, motion scale."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.benchmarks import AlgaeBloomGroundTruth
from distpatrol.benchmarks.algae_bloom import shore_push


def run(mask: np.ndarray, batch: int, ticks: int, **params) -> tuple[AlgaeBloomGroundTruth, list[np.ndarray]]:
    """A dynamic ground truth reset from seeds 0..batch-1, its initial particles, after ``ticks`` steps."""
    truth = AlgaeBloomGroundTruth(mask, batch, dynamic=True, **params)
    truth.reset(np.arange(batch), np.arange(batch))
    start = [truth.particles(b) for b in range(batch)]
    for _ in range(ticks):
        truth.step()
    return truth, start


def assert_on_water(truth: AlgaeBloomGroundTruth, mask: np.ndarray) -> None:
    """Every particle lies inside the grid on a water cell."""
    for b in range(truth.batch):
        cells = np.floor(truth.particles(b)).astype(int)
        assert (cells >= 0).all() and (cells < mask.shape).all()
        assert mask[cells[:, 0], cells[:, 1]].all()


def test_shore_push_points_into_the_water_next_to_land_only():
    mask = np.zeros((9, 12), bool)
    mask[1:-1, 1:-1] = True
    push = shore_push(mask, 4.0).reshape(9, 12, 2)
    np.testing.assert_allclose(push[4, 1], [0.0, 4.0], atol=1e-9)
    np.testing.assert_allclose(push[1, 6], [4.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(push[7, 10]), 4.0)
    assert (push[7, 10] < 0).all()
    assert not push[2:-2, 2:-2].any() and not push[~mask].any()


def test_bloom_and_particle_counts_within_bounds(island_lake):
    truth = AlgaeBloomGroundTruth(island_lake, 40, max_blooms=4, particles_per_bloom=(10, 20), warmup_steps=(0, 5))
    truth.reset(np.arange(40), np.arange(40))
    assert set(truth.bloom_counts.tolist()) == {1, 2, 3, 4}
    counts = truth.particle_counts
    assert (counts >= 10 * truth.bloom_counts).all() and (counts <= 20 * truth.bloom_counts).all()


@pytest.mark.paper
def test_particles_stay_on_the_authors_grid_for_500_ticks(ypacarai):
    truth, _ = run(ypacarai, 4, 500)
    assert_on_water(truth, ypacarai)
    counts = truth.particle_counts
    assert (truth.rejected_moves <= 1e-4 * counts * 800).all()


def test_particles_stay_on_a_lake_with_an_island(island_lake):
    truth, _ = run(island_lake, 4, 500)
    assert_on_water(truth, island_lake)
    assert (truth.rejected_moves <= 1e-3 * truth.particle_counts * 800).all()


def test_particles_stay_on_a_one_cell_channel():
    mask = np.zeros((5, 30), bool)
    mask[2, 1:-1] = True
    truth, _ = run(mask, 2, 100)
    assert_on_water(truth, mask)
    assert (truth.particle_counts >= 80).all()


def test_water_touching_the_grid_edge_acts_as_a_wall():
    truth, _ = run(np.ones((12, 12), bool), 3, 300)
    assert_on_water(truth, np.ones((12, 12), bool))


def test_more_blooms_than_water_cells():
    mask = np.zeros((4, 4), bool)
    mask[1:3, 1] = True
    truth = AlgaeBloomGroundTruth(mask, 1, max_blooms=6, warmup_steps=(0, 10))
    truth.reset(np.array([0]), np.array([3]))
    assert 1 <= truth.bloom_counts[0] <= 2
    assert_on_water(truth, mask)


@pytest.mark.paper
def test_blooms_drift_a_few_cells_in_200_ticks(ypacarai):
    truth, start = run(ypacarai, 8, 200)
    moved = np.array([np.linalg.norm(truth.particles(b) - start[b], axis=1).mean() for b in range(8)])
    assert (moved > 1.0).all() and (moved < 20.0).all()


def test_warm_up_moves_static_blooms(island_lake):
    frozen = AlgaeBloomGroundTruth(island_lake, 1, warmup_steps=(0, 0))
    warmed = AlgaeBloomGroundTruth(island_lake, 1, warmup_steps=(100, 100))
    for truth in (frozen, warmed):
        truth.reset(np.array([0]), np.array([5]))
    assert not np.array_equal(frozen.field, warmed.field)


def test_invalid_parameters(island_lake):
    with pytest.raises(ValueError, match="max_blooms"):
        AlgaeBloomGroundTruth(island_lake, 1, max_blooms=0)
    with pytest.raises(ValueError, match="particles_per_bloom"):
        AlgaeBloomGroundTruth(island_lake, 1, particles_per_bloom=(5, 2))
    with pytest.raises(ValueError, match="warmup_steps"):
        AlgaeBloomGroundTruth(island_lake, 1, warmup_steps=(-1, 2))


def test_expected_field_is_the_mean_over_re_runs_of_the_lake_itself(island_lake):
    truth = AlgaeBloomGroundTruth(island_lake, 3, warmup_steps=(20, 40))
    truth.reset(np.arange(3), np.array([5, 6, 7]))
    fields = truth.field.copy()
    mean = truth.expected_field(0, 64, np.random.default_rng(0))
    again = truth.expected_field(0, 64, np.random.default_rng(0))
    assert mean.shape == island_lake.shape and mean.dtype == np.float32
    np.testing.assert_array_equal(mean, again)
    assert not mean[~island_lake].any() and 0 <= mean.min() and mean.max() <= 1
    own = ((mean - fields[0]) ** 2)[island_lake].mean()
    others = [((truth.expected_field(b, 64, np.random.default_rng(0)) - fields[0]) ** 2)[island_lake].mean() for b in (1, 2)]
    assert own < 0.5 * min(others)
    np.testing.assert_array_equal(truth.field, fields)  # the lakes themselves are left as they were


def test_expected_field_refuses_a_dynamic_lake_and_no_draws(island_lake):
    static = AlgaeBloomGroundTruth(island_lake, 1)
    with pytest.raises(RuntimeError, match="never reset"):
        static.expected_field(0, 4, np.random.default_rng(0))
    static.reset(np.array([0]), np.array([1]))
    with pytest.raises(ValueError, match="draws must be >= 1"):
        static.expected_field(0, 0, np.random.default_rng(0))
    dynamic, _ = run(island_lake, 1, 0)
    with pytest.raises(ValueError, match="static lake"):
        dynamic.expected_field(0, 4, np.random.default_rng(0))
