"""A two-level sum tree in float64 with compiled batch updates and draws, which also tracks the smallest positive leaf."""

from __future__ import annotations

import numba
import numpy as np

#: A factor just below 1: x * _BELOW_ONE < x for every positive normal float64 x.
_BELOW_ONE = 1.0 - 2.0**-52

#: Leaves per block. An update rescans the BLOCK leaves of each touched block; a batch of draws
#: walks the capacity / BLOCK block sums once, plus BLOCK leaves per draw.
BLOCK = 64


class SumTree:
    """Leaf masses (positive, or 0 when empty) in blocks of B, each block keeping its sum and smallest positive leaf.

    The root (the total) is the sum of the block sums and the minimum the smallest block minimum.
    Blocks are recomputed from all their leaves on every update (never by adding a delta), so
    sums carry no drift. Zero leaves (empty or dead slots) are never drawn and never count as the
    minimum. Updates and draws are compiled loops (numba): a batch costs microseconds, where numpy's
    per-call overhead would dominate.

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
        self.update(np.zeros(0, np.int64), np.zeros(0))  # load the compiled kernels now, not in the first insert
        self.find(np.zeros(0))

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
        _update(self.flat, self.sums, self.mins, self.block, np.asarray(index, np.int64), np.asarray(values, np.float64))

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
        found = _find(self.flat, self.sums, self.block, np.asarray(fraction, np.float64))
        if len(found) and found[0] < 0:
            raise ValueError("no leaf has mass")
        return found


@numba.njit(cache=True, nogil=True)
def _update(flat, sums, mins, block, index, values):  # pragma: no cover - compiled
    """Write the leaves, then rescan each touched block (once per run of indices in it) for its sum and smallest positive leaf."""
    for i in range(len(index)):
        flat[index[i]] = values[i]
    last = -1
    for i in range(len(index)):
        b = index[i] // block
        if b == last:  # runs of slots in one block (inserts) rescan it once
            continue
        last = b
        total, smallest = 0.0, np.inf
        for j in range(b * block, (b + 1) * block):
            x = flat[j]
            total += x
            if 0.0 < x < smallest:
                smallest = x
        sums[b] = total
        mins[b] = smallest


@numba.njit(cache=True, nogil=True)
def _find(flat, sums, block, fraction):  # pragma: no cover - compiled
    """Descend for the draws in ascending order, so one walk over the block sums serves them all.

    The total is summed in the walk's order and a block's sum in its scan's order (as `_update`
    stored it), and each draw is clamped just below the mass it descends into, so it lands where
    the running sum strictly rises: on a leaf with mass. Returns -1s when every leaf is zero.
    """
    total = 0.0
    for b in range(len(sums)):
        total += sums[b]
    out = np.full(len(fraction), -1, dtype=np.int64)
    if not total > 0.0:
        return out
    b, before = 0, 0.0
    for i in np.argsort(fraction):
        u = min(fraction[i] * total, total * _BELOW_ONE)
        while b < len(sums) - 1 and before + sums[b] <= u:
            before += sums[b]
            b += 1
        rest = min(u - before, sums[b] * _BELOW_ONE)
        running = 0.0
        for j in range(b * block, (b + 1) * block):
            running += flat[j]
            if running > rest:
                out[i] = j
                break
    return out
