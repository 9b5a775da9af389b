"""The authors' static algae bloom (benchmark.algae_model=reference) and the config switch that picks it."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.benchmarks import (
    AlgaeBloomGroundTruth,
    ReferenceAlgaeBloomGroundTruth,
    ShekelGroundTruth,
    configured_ground_truth,
)
from distpatrol.config.errors import ConfigError
from distpatrol.config.load import load_config
from distpatrol.config.schema import BenchmarkConfig, EnvConfig, ExperimentConfig


def reference(mask: np.ndarray, lakes: int, first_seed: int = 0) -> ReferenceAlgaeBloomGroundTruth:
    truth = ReferenceAlgaeBloomGroundTruth(mask, lakes)
    truth.reset(np.arange(lakes), first_seed + np.arange(lakes))
    return truth


def test_fields_match_the_spec_figures_on_the_authors_grid(ypacarai):
    truth = reference(ypacarai, 200)
    water = truth.field[:, ypacarai]
    peaks, means = water.max(axis=1), water.mean(axis=1)
    # REFERENCE_SPEC §3.2: 1-4 blooms, not normalised: peak 0.96 on average (0.74-1.0), mean over water 0.06
    assert set(truth.bloom_counts.tolist()) == {1, 2, 3, 4}
    assert 0.9 < peaks.mean() < 1.0 and peaks.min() > 0.6 and peaks.max() <= 1.0 + 1e-6 and (peaks < 0.999).mean() > 0.5
    assert 0.04 < means.mean() < 0.09 and (water.min(axis=1) == 0).all()
    assert (truth.field[:, ~ypacarai] == 0).all()


def test_each_lake_is_its_seed_alone_and_nothing_moves(island_lake):
    truth = reference(island_lake, 3, first_seed=7)
    before = truth.field.copy()
    truth.step()
    np.testing.assert_array_equal(truth.field, before)
    alone = reference(island_lake, 1, first_seed=8)
    np.testing.assert_array_equal(alone.field[0], before[1])
    truth.reset(np.array([0]), np.array([99]))
    np.testing.assert_array_equal(truth.field[1:], before[1:])
    assert not np.array_equal(truth.field[0], before[0])


def test_the_reference_generator_is_static_only(island_lake):
    with pytest.raises(ValueError, match="algae_model=paper"):
        ReferenceAlgaeBloomGroundTruth(island_lake, 2, dynamic=True)
    with pytest.raises(ConfigError, match="benchmark.algae_model"):
        load_config(ExperimentConfig, None, ["env.benchmark=algae_bloom", "env.dynamic=true", "benchmark.algae_model=reference"])


@pytest.mark.parametrize(
    ("benchmark", "model", "cls"),
    [("shekel", "reference", ShekelGroundTruth), ("algae_bloom", "paper", AlgaeBloomGroundTruth),
     ("algae_bloom", "reference", ReferenceAlgaeBloomGroundTruth)],
)
def test_the_config_picks_the_generator_and_passes_its_parameters(benchmark, model, cls, island_lake):
    env = EnvConfig(map="test", benchmark=benchmark, batch=2)
    truth = configured_ground_truth(env, BenchmarkConfig(max_peaks=2, max_blooms=3, algae_model=model), island_lake)
    assert type(truth) is cls and truth.batch == 2
    if cls is AlgaeBloomGroundTruth:
        assert truth.max_blooms == 3
    if cls is ShekelGroundTruth:
        assert truth.max_peaks == 2
