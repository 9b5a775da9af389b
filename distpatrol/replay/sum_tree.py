"""A two-level sum tree in float64 with vectorised updates and draws, which also tracks the smallest positive leaf."""

from __future__ import annotations

import numpy as np

#: A factor just below 1: x * _BELOW_ONE < x for every positive normal float64 x.
_BELOW_ONE = 1.0 - 2.0**-52

#: Leaves per block. A draw costs a running sum over capacity / BLOCK block sums plus a search
#: inside one block of BLOCK leaves; 64 balances the two for 10^5..10^6 leaves.
BLOCK = 64


class SumTree:
    """Leaf masses (positive, or 0 when empty) in blocks of B, each block keeping its sum and smallest positive leaf.

    The root (the total) is the sum of the block sums and the minimum the smallest block minimum,
    so a batch update is a handful of numpy calls. Blocks are recomputed from all their leaves on
    every update (never by adding a delta), so sums carry no drift. Zero leaves (empty or dead
    slots) are never drawn and never count as the minimum.

    Examples:
        >>> tree = SumTree(5)
        >>> tree.update(np.array([0, 3]), np.array([2.0, 0.5]))
        >>> float(tree.total), float(tree.min_positive)
        (2.5, 0.5)
        >>> tree.find(np.array([0.1, 0.9])).tolist()
        [0, 3]
    """

    def __init__(self, capacity: int, block: int = BLOCK):
        """Args:
        capacity: number of leaves.
        block: leaves per block.
        """
        if capacity < 1 or block < 1:
            raise ValueError(f"need capacity >= 1 and block >= 1, got {capacity}, {block}")
        self.capacity, self.block = capacity, block
        blocks = -(-capacity // block)
        self.grid = np.zeros((blocks, block), dtype=np.float64)
        """The leaves as (blocks, block): row b holds the leaves of block b (padding stays 0)."""
        self.flat = self.grid.reshape(-1)
        """The same leaves as one vector."""
        self.sums = np.zeros(blocks, dtype=np.float64)
        self.mins = np.full(blocks, np.inf, dtype=np.float64)
        """Smallest positive leaf of each block (+inf when it has none)."""
        self._running = np.zeros(blocks + 1, dtype=np.float64)
        """Scratch for the running block sums of `find`, with a leading 0."""

    @property
    def total(self) -> float:
        """Sum of every leaf (the root)."""
        return self.sums.sum()

    @property
    def min_positive(self) -> float:
        """Smallest positive leaf (+inf when every leaf is zero)."""
        return self.mins.min()

    @property
    def leaves(self) -> np.ndarray:
        """A view of the `capacity` leaf values."""
        return self.flat[: self.capacity]

    @property
    def nbytes(self) -> int:
        """Bytes held by leaves and blocks."""
        return self.grid.nbytes + self.sums.nbytes + self.mins.nbytes

    def update(self, index: np.ndarray, values: np.ndarray) -> None:
        """Set leaves `index` to `values` (positive, or 0 to clear) and recompute their blocks.

        A repeated index keeps one of its values.
        """
        index = np.asarray(index, dtype=np.int64)
        self.flat[index] = values
        touched = index // self.block
        rows = np.take(self.grid, touched, axis=0)
        self.sums[touched] = rows.sum(axis=1)
        self.mins[touched] = np.minimum.reduce(rows, axis=1, where=rows > 0.0, initial=np.inf)

    def find(self, fraction: np.ndarray) -> np.ndarray:
        """For each f in [0, 1], the leaf j with prefix(j) <= f * total < prefix(j + 1).

        prefix(j) is the mass of leaves 0..j-1. A draw is first clamped just below the total (of the
        tree, then of its block), so it always falls where the running sum rises: a zero-mass leaf
        is never returned, even when rounding pushes a draw to or past a total.

        Args:
            fraction: (S,) fractions of the total mass.

        Returns:
            (S,) int64 leaf indices.

        Raises:
            ValueError: when every leaf is zero.
        """
        running = self._running
        np.cumsum(self.sums, out=running[1:])
        total = running[-1]
        if not total > 0.0:
            raise ValueError("no leaf has mass")
        u = np.minimum(np.asarray(fraction, dtype=np.float64) * total, total * _BELOW_ONE)
        block = np.searchsorted(running[1:], u, side="right")
        u -= running[block]
        within = np.add.accumulate(np.take(self.grid, block, axis=0), axis=1)
        np.minimum(u, within[:, -1] * _BELOW_ONE, out=u)
        return block * self.block + np.argmax(within > u[:, None], axis=1)
