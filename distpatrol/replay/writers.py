"""Writers: which slot a new item overwrites, with a generation stamp per slot."""

from __future__ import annotations

import numpy as np

from distpatrol.replay.kernels import claim


class RoundRobinWriter:
    """Hands out slots oldest first (a ring) and stamps each slot with a generation.

    The generation of a slot grows by one on every write and every invalidation, so a reference
    taken as (slot, generation) goes stale the moment the slot changes (update_if_present).

    Examples:
        >>> w = RoundRobinWriter(3)
        >>> w.claim(4).tolist(), w.generation.tolist()
        ([0, 1, 2, 0], [2, 1, 1])
    """

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.cursor = 0
        """Total slots handed out so far; the next slot is cursor % capacity."""
        self.generation = np.zeros(capacity, dtype=np.int64)

    def claim(self, n: int) -> np.ndarray:
        """The next `n` slots in ring order (repeating when n > capacity), their generations bumped."""
        slots = claim(self.generation, self.cursor, n)
        self.cursor += n
        return slots

    def invalidate(self, slots: np.ndarray) -> None:
        """Bump the generation of `slots` (unique) so references taken before go stale."""
        self.generation[slots] += 1

    def is_current(self, slots: np.ndarray, generations: np.ndarray) -> np.ndarray:
        """Which (slot, generation) references still name what the slot holds."""
        return self.generation[slots] == generations

    @property
    def filled(self) -> int:
        """Slots written at least once."""
        return min(self.cursor, self.capacity)

    @property
    def nbytes(self) -> int:
        """Bytes held by the stamps."""
        return self.generation.nbytes
