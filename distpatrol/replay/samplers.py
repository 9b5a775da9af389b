"""Samplers: which transition slots a batch takes, and the priorities behind that choice."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from distpatrol.replay.sum_tree import SumTree


class Sampler(Protocol):
    """Picks slots of live transitions; the buffer tells it which slots hold one.

    The buffer drives it as::

        sampler.add(slots)                          # new transitions, sampleable from now on
        index, weight = sampler.sample(64, beta, rng)
        q = sampler.masses(index)                   # what those slots weigh in the draw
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

    def masses(self, index: np.ndarray) -> np.ndarray:
        """The sampling mass q of live slots `index` (float64): P(i) = q_i / total_mass."""

    def mass_range(self, size: int) -> tuple[float, float]:
        """(total mass, smallest mass of a live slot) of the `size` live slots (size > 0)."""

    @property
    def nbytes(self) -> int:
        """Bytes held."""


def importance_weights(q: np.ndarray, q_min: float, beta: float) -> np.ndarray:
    """IS weights (M P(i))^-beta normalised by the largest, (M P_min)^-beta: (q_i / q_min)^-beta as float32.

    Examples:
        >>> importance_weights(np.array([1.0, 4.0]), 1.0, 0.5).tolist()
        [1.0, 0.5]
    """
    return np.power(np.asarray(q, dtype=np.float64) / q_min, -float(beta), dtype=np.float32)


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

    def masses(self, index: np.ndarray) -> np.ndarray:
        """Every live slot weighs 1."""
        return np.ones(len(index), dtype=np.float64)

    def mass_range(self, size: int) -> tuple[float, float]:
        """(size, 1): a uniform draw is a proportional one with unit masses."""
        return float(size), 1.0

    @property
    def nbytes(self) -> int:
        """Bytes held."""
        return self.live.nbytes


class PrioritizedSampler:
    """Proportional prioritization (Schaul et al. 2015): P(i) = q_i / sum_k q_k with q_i = (p_i + eps)^alpha.

    A sum tree holds q (0 for dead slots) and its smallest positive leaf. A batch of S takes one
    uniform draw in each of S equal segments of the total mass. The importance weight
    (M P(i))^-beta, normalised by the largest possible one, (M P_min)^-beta, reduces to
    (q_i / q_min)^-beta. New slots enter with the largest p + eps seen so far (at least 1).

    Examples:
        >>> s = PrioritizedSampler(4, alpha=1.0, eps=1.0)
        >>> s.add(np.arange(2))
        >>> s.update(np.array([0, 1]), np.array([0.0, 2.0]))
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
        if not eps > 0.0:
            raise ValueError(f"eps must be > 0 so every live slot keeps a chance, got {eps}")
        self.alpha = float(alpha)
        self.eps = float(eps)
        self.max_priority = 1.0
        """Largest p + eps seen so far (raw, before the exponent); new slots get it."""
        self.tree = SumTree(capacity)

    def add(self, index: np.ndarray) -> None:
        """Give slots `index` the largest priority seen so far."""
        self.tree.update(index, np.full(len(index), self.max_priority**self.alpha))

    def remove(self, index: np.ndarray) -> None:
        """Zero the mass of slots `index` so they are never drawn."""
        self.tree.update(index, np.zeros(len(index)))

    def update(self, index: np.ndarray, priorities: np.ndarray) -> None:
        """Store (p + eps)^alpha for live slots `index`.

        A slot listed twice keeps one of its priorities; within one sampled batch they are equal,
        since both rows are the same transition.
        """
        if len(index):
            raw = np.asarray(priorities, dtype=np.float64) + self.eps
            self.max_priority = max(self.max_priority, float(raw.max()))
            self.tree.update(index, raw**self.alpha)

    def sample(self, batch_size: int, beta: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Stratified proportional draw with IS weights (q_i / q_min)^-beta (needs a live slot)."""
        index = self.tree.find((np.arange(batch_size) + rng.random(batch_size)) / batch_size)
        return index, importance_weights(self.tree.flat[index], self.tree.min_positive, beta)

    def masses(self, index: np.ndarray) -> np.ndarray:
        """(p_i + eps)^alpha of slots `index`, as the tree holds them."""
        return self.tree.flat[np.asarray(index, dtype=np.int64)].copy()

    def mass_range(self, size: int) -> tuple[float, float]:
        """The tree's total and its smallest positive leaf."""
        return float(self.tree.total), float(self.tree.min_positive)

    def probabilities(self) -> np.ndarray:
        """P(i) of every slot (for tests and diagnostics)."""
        return self.tree.leaves / self.tree.total

    @property
    def nbytes(self) -> int:
        """Bytes held by the tree."""
        return self.tree.nbytes
