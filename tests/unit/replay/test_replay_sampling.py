"""Empirical draw frequencies and importance-sampling weights of the samplers."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.replay.samplers import PrioritizedSampler, UniformSampler


def _frequencies(sampler, capacity: int, draws: int, batch: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    counts = np.zeros(capacity)
    for _ in range(draws // batch):
        index, _ = sampler.sample(batch, 0.5, rng)
        counts += np.bincount(index, minlength=capacity)
    return counts / counts.sum()


def test_prioritized_frequencies_match_priorities_over_a_million_draws():
    capacity = 200
    sampler = PrioritizedSampler(capacity, alpha=0.7, eps=1e-6)
    live = np.arange(150)  # 50 slots never written
    sampler.add(live)
    rng = np.random.default_rng(1)
    sampler.update(live, rng.exponential(1.0, len(live)) * (rng.random(len(live)) < 0.9))  # some near eps
    sampler.remove(np.arange(0, 150, 7))  # dead slots
    expected = sampler.probabilities()
    observed = _frequencies(sampler, capacity, 1_000_000, 1000)
    assert np.abs(observed - expected).max() < 1e-3
    assert observed[expected == 0].sum() == 0


def test_uniform_frequencies_are_flat_over_live_slots():
    capacity = 100
    sampler = UniformSampler(capacity)
    sampler.add(np.arange(80))
    sampler.remove(np.arange(0, 80, 3))
    live = np.zeros(capacity, dtype=bool)
    live[:80] = True
    live[0:80:3] = False
    observed = _frequencies(sampler, capacity, 1_000_000, 1000)
    assert np.abs(observed - live / live.sum()).max() < 1e-3
    assert observed[~live].sum() == 0


def test_uniform_falls_back_to_an_exact_draw_when_most_slots_are_dead():
    sampler = UniformSampler(10_000)
    sampler.add(np.arange(10_000))
    sampler.remove(np.arange(1, 10_000))
    index, weight = sampler.sample(64, 1.0, np.random.default_rng(0))
    assert (index == 0).all() and (weight == 1).all()


@pytest.mark.parametrize("beta", [0.0, 0.4, 1.0])
def test_importance_weights_are_exact_on_a_small_case(beta):
    alpha, eps = 0.5, 0.01
    raw = np.array([0.0, 1.0, 4.0, 9.0])
    sampler = PrioritizedSampler(6, alpha=alpha, eps=eps)
    sampler.add(np.arange(4))
    sampler.update(np.arange(4), raw)
    q = (raw + eps) ** alpha
    p = q / q.sum()
    n = len(q)
    max_weight = (n * p.min()) ** -beta
    index, weight = sampler.sample(1000, beta, np.random.default_rng(3))
    np.testing.assert_allclose(weight, (n * p[index]) ** -beta / max_weight, rtol=1e-6)
    assert weight.dtype == np.float32 and weight.max() <= 1.0


def test_new_slots_take_the_largest_priority_seen():
    sampler = PrioritizedSampler(4, alpha=1.0, eps=0.5)
    sampler.add(np.array([0]))
    assert sampler.tree.leaves[0] == 1.0  # starts at 1
    sampler.update(np.array([0]), np.array([2.5]))
    sampler.add(np.array([1]))
    assert sampler.tree.leaves[1] == 3.0  # p + eps of the largest update


def test_stratified_draws_cover_every_segment():
    """One draw per equal segment of the mass: with equal priorities, a batch of S over S slots takes each once."""
    sampler = PrioritizedSampler(64, alpha=1.0, eps=1e-6)
    sampler.add(np.arange(64))
    index, _ = sampler.sample(64, 1.0, np.random.default_rng(0))
    np.testing.assert_array_equal(index, np.arange(64))
