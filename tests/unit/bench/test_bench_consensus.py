"""bench consensus: the closest approach of every pair over a step, against dense sampling, and its counts."""

from __future__ import annotations

import numpy as np

from distpatrol.bench.consensus import step_closest_distances
from distpatrol.testing.oracles import sampled_min_separation


def test_closest_distances_of_every_pair_match_dense_sampling():
    rng = np.random.default_rng(3)
    before = rng.integers(0, 20, (5, 4, 2))
    after = before + rng.integers(-3, 4, (5, 4, 2))
    dist = step_closest_distances(before, after)
    assert dist.shape == (5, 6)  # 4 agents: 6 pairs per lake
    sampled = sampled_min_separation(before, after, instants=4001)
    np.testing.assert_allclose(dist.min(axis=1), sampled, atol=1e-3)


def test_crossing_boats_meet_halfway():
    before = np.array([[[0, 0], [0, 2]]])
    after = np.array([[[2, 2], [2, 0]]])
    assert step_closest_distances(before, after)[0, 0] == 0.0
