"""Property tests over seeds and random lakes: every field is a valid importance map, every particle floats."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from distpatrol.benchmarks import BENCHMARKS, AlgaeBloomGroundTruth, make_ground_truth
from distpatrol.maps.procedural import random_lake

seeds = st.integers(min_value=0, max_value=2**63 - 1)


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(BENCHMARKS), lake_seed=st.integers(0, 10_000), seed=seeds, dynamic=st.booleans())
def test_any_seed_on_any_lake_gives_a_normalised_field(name, lake_seed, seed, dynamic):
    mask = random_lake(lake_seed, (18, 22)).mask
    params = {"warmup_steps": (0, 40)} if name == "algae_bloom" else {}
    truth = make_ground_truth(name, mask, 1, dynamic=dynamic, **params)
    truth.reset(np.array([0]), np.array([seed]))
    for _ in range(3):
        truth.step()
    field = truth.field[0]
    assert (field[~mask] == 0).all()
    assert field[mask].min() == 0 and field[mask].max() == 1
    assert ((field >= 0) & (field <= 1)).all()


@settings(max_examples=15, deadline=None)
@given(lake_seed=st.integers(0, 10_000), seed=seeds)
def test_algae_particles_never_leave_the_water(lake_seed, seed):
    mask = random_lake(lake_seed, (18, 22)).mask
    truth = AlgaeBloomGroundTruth(mask, 1, dynamic=True, warmup_steps=(0, 100))
    truth.reset(np.array([0]), np.array([seed]))
    for _ in range(50):
        truth.step()
    cells = np.floor(truth.particles(0)).astype(int)
    assert mask[cells[:, 0], cells[:, 1]].all()
    assert 1 <= truth.bloom_counts[0] <= 6
