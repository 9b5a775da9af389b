"""Samplers: which transition slots a batch takes, and the priorities behind that choice."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from distpatrol.replay.sum_tree import SegmentTree, SumTree


class Sampler(Protocol):
    """Picks slots of live transitions; the buffer tells it which slots hold one.

    The buffer drives it as::

        sampler.add(slots)                          # new transitions, sampleable from now on
        index, weight = sampler.sample(64, beta, rng)
        sampler.update(index, priorities)           # raw |delta| or delta^2 of live slots
        sampler.remove(slots)                       # evicted or invalidated: never sampled again
    """

    def add(self, index: np.ndarray) -> None:
        """Make slots `index` (unique) sampleable, as new transitions."""

    def remove(self, index: np.ndarray) -> None:
        """Never sample slots `index` again (until re-added)."""

    def update(self, index: np.ndarray, priorities: np.ndarray) -> None:
        """Set the raw priorities of live slots `index`."""

    def sample(self, batch_size: int, beta: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw `batch_size` live slots: (index int64, importance weight float32)."""

    @property
    def nbytes(self) -> int:
        """Bytes held."""


class UniformSampler:
    """Every live slot equally likely, with replacement; all importance weights are 1.

    Examples:
        >>> s = UniformSampler(8)
        >>> s.add(np.arange(4))
        >>> index, weight = s.sample(3, 1.0, np.random.default_rng(0))
        >>> bool((index < 4).all()), weight.tolist()
        (True, [1.0, 1.0, 1.0])
    """

    #: Rounds of rejection before drawing from the explicit list of live slots.
    REJECTION_ROUNDS = 4

    def __init__(self, capacity: int):
        self.live = np.zeros(capacity, dtype=bool)
        self.high = 0
        """One past the highest slot ever added: draws come from [0, high)."""

    def add(self, index: np.ndarray) -> None:
        """Make slots `index` sampleable."""
        index = np.asarray(index, dtype=np.int64)
        self.live[index] = True
        if len(index):
            self.high = max(self.high, int(index.max()) + 1)

    def remove(self, index: np.ndarray) -> None:
        """Never sample slots `index` again."""
        self.live[np.asarray(index, dtype=np.int64)] = False

    def update(self, index: np.ndarray, priorities: np.ndarray) -> None:
        """Priorities do not change a uniform draw."""

    def sample(self, batch_size: int, beta: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw live slots uniformly (rejection over [0, high), then an exact draw if too many are dead)."""
        index = rng.integers(0, self.high, batch_size)
        for _ in range(self.REJECTION_ROUNDS):
            dead = ~self.live[index]
            if not dead.any():
                return index, np.ones(batch_size, dtype=np.float32)
            index[dead] = rng.integers(0, self.high, int(dead.sum()))
        dead = ~self.live[index]
        if dead.any():
            index[dead] = rng.choice(np.flatnonzero(self.live), int(dead.sum()))
        return index, np.ones(batch_size, dtype=np.float32)

    @property
    def nbytes(self) -> int:
        """Bytes held."""
        return self.live.nbytes


class PrioritizedSampler:
    """Proportional prioritization (Schaul et al. 2015): P(i) = q_i / sum_k q_k with q_i = (p_i + eps)^alpha.

    A sum tree holds q (0 for dead slots) and a min tree holds q of live slots (+inf for dead
    ones). A batch of S takes one uniform draw in each of S equal segments of the total mass. The
    importance weight (M P(i))^-beta, normalised by the largest possible one, (M P_min)^-beta,
    reduces to (q_i / q_min)^-beta. New slots enter with the largest p + eps seen so far (at least 1).

    Examples:
        >>> s = PrioritizedSampler(4, alpha=1.0, eps=0.0)
        >>> s.add(np.arange(2))
        >>> s.update(np.array([0, 1]), np.array([1.0, 3.0]))
        >>> s.probabilities()[:2].tolist()
        [0.25, 0.75]
        >>> index, weight = s.sample(2, 1.0, np.random.default_rng(0))
        >>> bool(np.allclose(weight, np.where(index == 0, 1.0, 1 / 3)))
        True
    """

    def __init__(self, capacity: int, *, alpha: float, eps: float):
        """Args:
        capacity: number of slots.
        alpha: priority exponent (0 = uniform).
        eps: added to every raw priority so no live slot has zero probability.
        """
        self.alpha = float(alpha)
        self.eps = float(eps)
        self.max_priority = 1.0
        """Largest p + eps seen so far (raw, before the exponent); new slots get it."""
        self.sums = SumTree(capacity)
        self.mins = SegmentTree(capacity, np.minimum, np.inf)

    def add(self, index: np.ndarray) -> None:
        """Give slots `index` the largest priority seen so far."""
        q = np.full(len(index), self.max_priority**self.alpha)
        self.sums.update(index, q)
        self.mins.update(index, q)

    def remove(self, index: np.ndarray) -> None:
        """Zero the mass of slots `index` so they are never drawn."""
        self.sums.update(index, np.zeros(len(index)))
        self.mins.update(index, np.full(len(index), np.inf))

    def update(self, index: np.ndarray, priorities: np.ndarray) -> None:
        """Store (p + eps)^alpha for live slots `index`; a slot listed twice keeps its last priority."""
        index, priorities = _last_of_each(np.asarray(index, dtype=np.int64), np.asarray(priorities, np.float64))
        if not len(index):
            return
        raw = priorities + self.eps
        self.max_priority = max(self.max_priority, float(raw.max()))
        q = raw**self.alpha
        self.sums.update(index, q)
        self.mins.update(index, q)

    def sample(self, batch_size: int, beta: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Stratified proportional draw with IS weights (q_i / q_min)^-beta (needs a live slot)."""
        if not self.sums.root > 0.0:
            raise ValueError("no live slot to sample")
        index = self.sums.find((np.arange(batch_size) + rng.random(batch_size)) / batch_size)
        q = self.sums.padded[index]
        weight = (q / self.mins.root) ** (-float(beta))
        return index, weight.astype(np.float32)

    def probabilities(self) -> np.ndarray:
        """P(i) of every slot (for tests and diagnostics)."""
        return self.sums.leaves / self.sums.root

    @property
    def nbytes(self) -> int:
        """Bytes held by both trees."""
        return self.sums.nbytes + self.mins.nbytes


def _last_of_each(index: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique indices, each with the value of its last occurrence."""
    unique, first_in_reversed = np.unique(index[::-1], return_index=True)
    return unique, values[::-1][first_in_reversed]
