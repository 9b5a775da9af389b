"""Shallow segment trees in float64 with vectorised updates: sums for sampling, minima for IS weights."""

from __future__ import annotations

import numpy as np

#: Children per node: 200,000 leaves need 4 levels above them, so a batch update is a few numpy calls.
BRANCHING = 32


class SegmentTree:
    """A B-ary tree over `capacity` leaves whose nodes hold `op` of their children.

    `levels[0]` holds the leaves and `levels[-1]` the root; node i of level l has children
    B i .. B i + B - 1 of level l - 1. Every level below the root is padded with `neutral` to a
    multiple of B. Parents are recomputed from all their children (never by adding a delta), so
    sums carry no drift.

    Examples:
        >>> tree = SegmentTree(5, np.minimum, np.inf)
        >>> tree.update(np.array([0, 3]), np.array([2.0, 0.5]))
        >>> float(tree.root)
        0.5
    """

    def __init__(self, capacity: int, op: np.ufunc, neutral: float, branching: int = BRANCHING):
        """Args:
        capacity: number of leaves.
        op: binary ufunc whose `reduce` combines children (np.add, np.minimum).
        neutral: value of an empty leaf (0 for sums, +inf for minima).
        branching: children per node.
        """
        if capacity < 1 or branching < 2:
            raise ValueError(f"need capacity >= 1 and branching >= 2, got {capacity}, {branching}")
        self.capacity, self.op, self.branching = capacity, op, branching
        self.levels: list[np.ndarray] = []
        size = capacity
        while True:
            nodes = -(-size // branching)
            self.levels.append(np.full(nodes * branching, neutral, dtype=np.float64))
            if nodes == 1:
                break
            size = nodes
        self.levels.append(np.full(1, neutral, dtype=np.float64))

    @property
    def root(self) -> float:
        """`op` over every leaf."""
        return self.levels[-1][0]

    @property
    def leaves(self) -> np.ndarray:
        """A view of the `capacity` leaf values."""
        return self.levels[0][: self.capacity]

    @property
    def nbytes(self) -> int:
        """Bytes held by the nodes."""
        return sum(level.nbytes for level in self.levels)

    def update(self, index: np.ndarray, values: np.ndarray) -> None:
        """Set leaves `index` to `values` and recompute their ancestors (a repeated index keeps one value)."""
        node = np.asarray(index, dtype=np.int64)
        self.levels[0][node] = values
        for below, level in zip(self.levels[:-1], self.levels[1:]):
            node = node // self.branching
            level[node] = self.op.reduce(below.reshape(-1, self.branching)[node], axis=1)


class SumTree(SegmentTree):
    """Sums of non-negative leaf masses, with vectorised prefix-sum search."""

    def __init__(self, capacity: int, branching: int = BRANCHING):
        super().__init__(capacity, np.add, 0.0, branching)

    def find(self, mass: np.ndarray) -> np.ndarray:
        """For each prefix mass u in [0, root), the leaf j with sum(leaves[:j]) <= u < sum(leaves[:j+1]).

        The descent never enters a child of zero mass, so a zero leaf is never returned, even when
        rounding pushes u to or past a node's total (it then takes the first child that reaches it).

        Args:
            mass: (S,) prefix masses.

        Returns:
            (S,) int64 leaf indices.
        """
        b = self.branching
        u = np.array(mass, dtype=np.float64)
        node = np.zeros(len(u), dtype=np.int64)
        rows = np.arange(len(u))
        for level in reversed(self.levels[:-1]):
            children = level.reshape(-1, b)[node]
            cum = np.cumsum(children, axis=1)
            # children past the last one with mass repeat the node's total and are never counted
            child = np.count_nonzero((cum <= u[:, None]) & (cum < cum[:, -1:]), axis=1)
            u -= np.where(child > 0, cum[rows, child - 1], 0.0)
            node = node * b + child
        return node
