"""Flat binary segment trees in float64 with vectorised updates: sums for sampling, minima for IS weights."""

from __future__ import annotations

import numpy as np


class SegmentTree:
    """A complete binary tree over `capacity` leaves whose nodes hold `op` of their children.

    Node 1 is the root, node i has children 2i and 2i + 1, and leaf j is node `size + j`, where
    `size` is the smallest power of two >= capacity. Unused leaves hold `neutral`.

    Examples:
        >>> tree = SegmentTree(5, np.minimum, np.inf)
        >>> tree.update(np.array([0, 3]), np.array([2.0, 0.5]))
        >>> float(tree.root)
        0.5
    """

    def __init__(self, capacity: int, op: np.ufunc, neutral: float):
        """Args:
        capacity: number of leaves.
        op: binary ufunc combining two children (np.add, np.minimum).
        neutral: value of an empty leaf (0 for sums, +inf for minima).
        """
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.size = 1 << max(0, (capacity - 1).bit_length())
        self.depth = self.size.bit_length() - 1
        self.op = op
        self.neutral = float(neutral)
        self.nodes = np.full(2 * self.size, self.neutral, dtype=np.float64)

    @property
    def root(self) -> float:
        """`op` over every leaf."""
        return self.nodes[1]

    @property
    def leaves(self) -> np.ndarray:
        """A view of the `capacity` leaf values."""
        return self.nodes[self.size : self.size + self.capacity]

    @property
    def nbytes(self) -> int:
        """Bytes held by the nodes."""
        return self.nodes.nbytes

    def update(self, index: np.ndarray, values: np.ndarray) -> None:
        """Set leaves `index` to `values` and recompute their ancestors level by level.

        Parents are recomputed from both children (never by adding a delta), so the sums carry no
        drift. A repeated index takes one of its values; callers pass unique indices.
        """
        node = np.asarray(index, dtype=np.int64) + self.size
        self.nodes[node] = values
        for _ in range(self.depth):
            node >>= 1
            self.nodes[node] = self.op(self.nodes[2 * node], self.nodes[2 * node + 1])


class SumTree(SegmentTree):
    """Sums of non-negative leaf masses, with vectorised prefix-sum search."""

    def __init__(self, capacity: int):
        super().__init__(capacity, np.add, 0.0)

    def find(self, mass: np.ndarray) -> np.ndarray:
        """For each prefix mass u in [0, root), the leaf j with sum(leaves[:j]) <= u < sum(leaves[:j+1]).

        The descent never enters a subtree of zero mass, so a zero leaf is never returned even when
        rounding pushes u to or past the total.

        Args:
            mass: (S,) prefix masses.

        Returns:
            (S,) int64 leaf indices.
        """
        u = np.array(mass, dtype=np.float64)
        node = np.ones(len(u), dtype=np.int64)
        for _ in range(self.depth):
            left = self.nodes[2 * node]
            right = 2 * node + 1
            go_right = (u >= left) & (self.nodes[right] > 0.0)
            u -= np.where(go_right, left, 0.0)
            node = 2 * node + go_right
        return node - self.size
