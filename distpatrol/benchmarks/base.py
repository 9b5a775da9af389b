"""The GroundTruth protocol and the grid bookkeeping its implementations share."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from distpatrol.benchmarks.blur import water_mask


@runtime_checkable
class GroundTruth(Protocol):
    """B independent importance fields on one lake grid: reset(index, seeds), then per tick read(...) and step()."""

    batch: int
    """Number of independent lakes B."""
    dynamic: bool
    """Whether ``step()`` moves the field."""

    def reset(self, index: np.ndarray, seeds: np.ndarray) -> None:
        """Redraw lakes ``index`` (ints in 0..B-1), lake ``index[i]`` from ``seeds[i]`` only."""
        ...

    def step(self) -> None:
        """Advance every lake by one env tick; a no-op when static."""
        ...

    @property
    def field(self) -> np.ndarray:
        """The (B, H, W) float32 fields: 0 on land, in [0, 1] on water (min 0 and max 1 unless a generator says otherwise)."""
        ...

    def read(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Return the (B, K) float32 field values at cells ``rows``/``cols`` of shape (B, K)."""
        ...


class GridGroundTruth:
    """Shared state of a ground truth on one grid: mask, batch, per-lake generators, field and reads."""

    def __init__(self, mask: object, batch: int, *, dynamic: bool) -> None:
        """Store the water mask (an (H, W) bool array or any object with ``.mask``) and allocate B lakes."""
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.mask = water_mask(mask)
        self.shape = self.mask.shape
        self.batch = int(batch)
        self.dynamic = bool(dynamic)
        self._rngs: list[np.random.Generator | None] = [None] * self.batch
        self._field = np.zeros((self.batch, *self.shape), dtype=np.float32)

    def _check_reset(self, index: np.ndarray, seeds: np.ndarray) -> np.ndarray:
        """Validate ``reset`` arguments, start each lake's generator from its seed, return ``index`` as ints."""
        index = np.atleast_1d(np.asarray(index)).astype(np.int64)
        seeds = np.atleast_1d(np.asarray(seeds))
        if index.ndim != 1 or index.shape != seeds.shape:
            raise ValueError(f"index and seeds must be 1-D of equal length, got {index.shape} and {seeds.shape}")
        if index.size and (index.min() < 0 or index.max() >= self.batch):
            raise ValueError(f"index must lie in 0..{self.batch - 1}, got {index.tolist()}")
        if np.unique(index).size != index.size:
            raise ValueError(f"index has repeated lakes: {index.tolist()}")
        for b, seed in zip(index, seeds):
            self._rngs[b] = np.random.default_rng(int(seed))
        return index

    def _require_reset(self) -> None:
        """Raise if some lake was never reset."""
        if any(rng is None for rng in self._rngs):
            missing = [b for b, rng in enumerate(self._rngs) if rng is None]
            raise RuntimeError(f"lakes {missing} were never reset; call reset(index, seeds) first")

    @property
    def field(self) -> np.ndarray:
        """The (B, H, W) float32 fields as a read-only view that ``reset`` and ``step`` update in place."""
        self._require_reset()
        view = self._field.view()
        view.flags.writeable = False
        return view

    def read(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Return the (B, K) float32 field values at cells ``rows``/``cols`` of shape (B, K)."""
        self._require_reset()
        rows, cols = np.asarray(rows), np.asarray(cols)
        if rows.shape != cols.shape or rows.ndim != 2 or rows.shape[0] != self.batch:
            raise ValueError(f"rows and cols must both be (B={self.batch}, K), got {rows.shape} and {cols.shape}")
        height, width = self.shape
        if ((rows < 0) | (rows >= height) | (cols < 0) | (cols >= width)).any():
            raise IndexError(f"cells must lie inside the {height}x{width} grid")
        flat = self._field.reshape(self.batch, -1)
        return np.take_along_axis(flat, rows * width + cols, axis=1)
