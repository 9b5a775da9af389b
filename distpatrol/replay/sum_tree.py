"""Two-level segment trees in float64 with vectorised updates: sums for sampling, minima for IS weights."""

from __future__ import annotations

import numpy as np

#: Leaves per block. A draw costs a running sum over capacity / BLOCK block values plus a search
#: inside one block of BLOCK leaves; 64 balances the two for 10^5..10^6 leaves.
BLOCK = 64


class SegmentTree:
    """Leaves in blocks of B, each block holding `op` of its leaves, and the root `op` of the blocks.

    Block values are recomputed from all their leaves on every update (never by adding a delta), so
    sums carry no drift. Two levels keep a batch update to two numpy gathers.

    Examples:
        >>> tree = SegmentTree(5, np.minimum, np.inf)
        >>> tree.update(np.array([0, 3]), np.array([2.0, 0.5]))
        >>> float(tree.root)
        0.5
    """

    def __init__(self, capacity: int, op: np.ufunc, neutral: float, block: int = BLOCK):
        """Args:
        capacity: number of leaves.
        op: binary ufunc whose `reduce` combines values (np.add, np.minimum).
        neutral: value of an empty leaf (0 for sums, +inf for minima).
        block: leaves per block.
        """
        if capacity < 1 or block < 1:
            raise ValueError(f"need capacity >= 1 and block >= 1, got {capacity}, {block}")
        self.capacity, self.op, self.block = capacity, op, block
        blocks = -(-capacity // block)
        self.padded = np.full(blocks * block, neutral, dtype=np.float64)
        self.blocks = np.full(blocks, neutral, dtype=np.float64)

    @property
    def root(self) -> float:
        """`op` over every leaf."""
        return self.op.reduce(self.blocks)

    @property
    def leaves(self) -> np.ndarray:
        """A view of the `capacity` leaf values."""
        return self.padded[: self.capacity]

    @property
    def nbytes(self) -> int:
        """Bytes held by leaves and blocks."""
        return self.padded.nbytes + self.blocks.nbytes

    def update(self, index: np.ndarray, values: np.ndarray) -> None:
        """Set leaves `index` to `values` and recompute their blocks (a repeated index keeps one value)."""
        index = np.asarray(index, dtype=np.int64)
        self.padded[index] = values
        touched = index // self.block
        self.blocks[touched] = self.op.reduce(self.padded.reshape(-1, self.block)[touched], axis=1)


class SumTree(SegmentTree):
    """Sums of non-negative leaf masses, with a vectorised prefix-sum search."""

    def __init__(self, capacity: int, block: int = BLOCK):
        super().__init__(capacity, np.add, 0.0, block)

    def find(self, fraction: np.ndarray) -> np.ndarray:
        """For each f in [0, 1), the leaf j with prefix(j) <= f * total < prefix(j + 1).

        prefix(j) is the mass of leaves 0..j-1. A block, then a leaf, is taken only where the running
        sum rises, so a zero-mass leaf is never returned, even when rounding pushes a draw to or past
        a block's total (it then takes the first leaf that reaches it). Needs a positive total.

        Args:
            fraction: (S,) fractions of the total mass.

        Returns:
            (S,) int64 leaf indices.
        """
        running = np.cumsum(self.blocks)
        total = running[-1]
        u = np.asarray(fraction, dtype=np.float64) * total
        first_full = np.searchsorted(running, total, side="left")
        block = np.minimum(np.searchsorted(running, u, side="right"), first_full)
        u = u - np.where(block > 0, running[block - 1], 0.0)
        within = np.cumsum(self.padded.reshape(-1, self.block)[block], axis=1)
        # leaves past the last one with mass repeat the block's total and are never counted
        leaf = np.count_nonzero((within <= u[:, None]) & (within < within[:, -1:]), axis=1)
        return block * self.block + leaf
