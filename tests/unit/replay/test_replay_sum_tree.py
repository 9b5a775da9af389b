"""The sum tree, prioritized sampler and round-robin writer against a naive numpy model (hypothesis state machine)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from distpatrol.replay.samplers import PrioritizedSampler
from distpatrol.replay.sum_tree import SumTree
from distpatrol.replay.writers import RoundRobinWriter

ALPHA, EPS = 0.6, 1e-3


class PrioritizedReplayMachine(RuleBasedStateMachine):
    """Drives writer + sampler the way ReplayBuffer does and checks them against plain arrays."""

    @initialize(capacity=st.integers(1, 150), block=st.sampled_from([1, 2, 7, 64]))
    def setup(self, capacity, block):
        self.capacity = capacity
        self.writer = RoundRobinWriter(capacity)
        self.sampler = PrioritizedSampler(capacity, alpha=ALPHA, eps=EPS)
        self.sampler.tree = SumTree(capacity, block)
        self.q = np.zeros(capacity)  # the model: (p + eps)^alpha of live slots, 0 elsewhere
        self.generation = np.zeros(capacity, dtype=np.int64)
        self.written = 0
        self.max_raw = 1.0
        self.rng = np.random.default_rng(0)

    @rule(n=st.integers(1, 40))
    def insert(self, n):
        n = min(n, self.capacity)
        slots = self.writer.claim(n)
        expected = (self.written + np.arange(n)) % self.capacity  # oldest first
        np.testing.assert_array_equal(slots, expected)
        self.written += n
        self.sampler.add(slots)
        self.q[slots] = self.max_raw**ALPHA
        self.generation[slots] += 1

    @precondition(lambda self: self.q.any())
    @rule(data=st.data())
    def update_if_present(self, data):
        live = np.flatnonzero(self.q > 0)
        index = np.array(data.draw(st.lists(st.sampled_from(live.tolist()), min_size=1, max_size=20)))
        stale = np.array(data.draw(st.lists(st.booleans(), min_size=len(index), max_size=len(index))))
        # one priority per slot: a slot sampled twice in a batch gets the same TD error twice
        drawn = data.draw(st.lists(st.floats(0.0, 50.0), min_size=len(live), max_size=len(live)))
        per_slot = dict(zip(live.tolist(), drawn))
        priorities = np.array([per_slot[i] for i in index.tolist()])
        generation = self.generation[index] - stale
        current = self.writer.is_current(index, generation)
        np.testing.assert_array_equal(current, ~stale)
        self.sampler.update(index[current], priorities[current])
        for i in index[current].tolist():
            self.q[i] = (per_slot[i] + EPS) ** ALPHA
            self.max_raw = max(self.max_raw, per_slot[i] + EPS)

    @precondition(lambda self: self.q.any())
    @rule(data=st.data())
    def invalidate(self, data):
        live = np.flatnonzero(self.q > 0).tolist()
        slots = np.array(sorted(set(data.draw(st.lists(st.sampled_from(live), min_size=1, max_size=10)))))
        self.writer.invalidate(slots)
        self.sampler.remove(slots)
        self.q[slots] = 0.0
        self.generation[slots] += 1

    @precondition(lambda self: self.q.any())
    @rule(batch=st.integers(1, 64), beta=st.floats(0.0, 1.0))
    def sample(self, batch, beta):
        index, weight = self.sampler.sample(batch, beta, self.rng)
        assert (self.q[index] > 0).all(), "a zero-priority slot was drawn"
        p = self.q / self.q.sum()
        n = np.count_nonzero(self.q)
        naive = (n * p[index]) ** -beta / ((n * p[self.q > 0].min()) ** -beta)
        np.testing.assert_allclose(weight, naive, rtol=1e-5)

    @invariant()
    def tree_matches_model(self):
        if not hasattr(self, "q"):
            return
        tree = self.sampler.tree
        # numpy's vectorised power may differ from the model's scalar ** by an ulp: equal to 1e-12, zeros exactly
        np.testing.assert_allclose(tree.leaves, self.q, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(tree.leaves == 0, self.q == 0)
        np.testing.assert_allclose(tree.total, self.q.sum(), rtol=1e-12)
        np.testing.assert_allclose(tree.sums, tree.grid.sum(axis=1), rtol=1e-12)
        positive = self.q[self.q > 0]
        assert tree.min_positive == pytest.approx(positive.min() if len(positive) else np.inf, rel=1e-12)
        np.testing.assert_array_equal(self.writer.generation, self.generation)


TestPrioritizedReplayMachine = PrioritizedReplayMachine.TestCase
TestPrioritizedReplayMachine.settings = settings(
    max_examples=60, stateful_step_count=30, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


def test_find_never_returns_zero_leaves_at_the_edges():
    """Draws at 0 and at (or past, by rounding) the total land on leaves with mass."""
    tree = SumTree(300, block=8)
    leaves = np.zeros(300)
    leaves[[3, 77, 150, 151, 290]] = [1e-9, 2.5, 1.0, 1e6, 3e-3]
    tree.update(np.flatnonzero(leaves), leaves[leaves > 0])
    found = tree.find(np.array([0.0, 1e-18, 0.5, 1.0 - 1e-16, 1.0]))
    assert (leaves[found] > 0).all()
    assert found[-1] == 290


def test_empty_tree_refuses_to_draw():
    with pytest.raises(ValueError):
        SumTree(10).find(np.array([0.5]))


def test_sampler_needs_positive_eps():
    with pytest.raises(ValueError):
        PrioritizedSampler(4, alpha=0.5, eps=0.0)
