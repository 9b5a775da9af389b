"""Shekel benchmark: a smooth field with 1..max_peaks peaks, f(p) = sum_i 1 / (c_i + |p - a_i|^2)."""

from __future__ import annotations

import numpy as np

from distpatrol.benchmarks.base import GridGroundTruth
from distpatrol.benchmarks.blur import normalise_over_water

DOMAIN_ROWS = 10.0
"""Extent of the map's rows in Shekel domain units; columns span DOMAIN_ROWS * W / H (square cells)."""


class ShekelGroundTruth(GridGroundTruth):
    """Batched Shekel fields; when dynamic each peak drifts at ``speed`` domain units per tick, reflecting at the edges.

    Cell (r, c) sits at p = ((r + 0.5) u, (c + 0.5) u) with u = DOMAIN_ROWS / H, so rows span [0, 10) and
    columns [0, 10 W / H) with the same unit (the authors' code divides columns by H and rows by W).
    The default ``speed`` = 0.01 domain units per tick is 0.057 cells per tick on a 57-row map,
    i.e. ~11 cells over a 200-tick episode.
    """

    def __init__(
        self,
        mask: object,
        batch: int,
        *,
        max_peaks: int = 6,
        width_range: tuple[float, float] = (0.5, 2.5),
        dynamic: bool = False,
        speed: float = 0.01,
    ) -> None:
        """Set up B lakes on ``mask``; call ``reset`` before use."""
        super().__init__(mask, batch, dynamic=dynamic)
        if max_peaks < 1:
            raise ValueError(f"max_peaks must be >= 1, got {max_peaks}")
        if not 0 < width_range[0] <= width_range[1]:
            raise ValueError(f"width_range must satisfy 0 < low <= high, got {width_range}")
        self.max_peaks = int(max_peaks)
        self.width_range = (float(width_range[0]), float(width_range[1]))
        self.speed = float(speed)
        unit = DOMAIN_ROWS / self.shape[0]
        self.extent = np.array([self.shape[0] * unit, self.shape[1] * unit])
        self._cells = np.flatnonzero(self.mask)
        self._points = ((np.argwhere(self.mask) + 0.5) * unit).T.astype(np.float32)
        self._centres = np.zeros((self.batch, self.max_peaks, 2))
        self._velocity = np.zeros((self.batch, self.max_peaks, 2))
        self._widths = np.ones((self.batch, self.max_peaks), dtype=np.float32)
        self._active = np.zeros((self.batch, self.max_peaks), dtype=bool)

    @property
    def peak_counts(self) -> np.ndarray:
        """Number of peaks of each lake, shape (B,)."""
        return self._active.sum(axis=1)

    @property
    def peak_centres(self) -> np.ndarray:
        """Peak centres in domain units (row, col), shape (B, max_peaks, 2); unused slots are padding."""
        return self._centres.copy()

    def reset(self, index: np.ndarray, seeds: np.ndarray) -> None:
        """Draw peak count, centres, widths and drift directions of lakes ``index`` from ``seeds``."""
        index = self._check_reset(index, seeds)
        low, high = self.width_range
        for b in index:
            rng = self._rngs[b]
            n = int(rng.integers(1, self.max_peaks + 1))
            angle = rng.uniform(0.0, 2.0 * np.pi, n)
            self._active[b] = np.arange(self.max_peaks) < n
            self._centres[b, :n] = rng.random((n, 2)) * self.extent
            self._widths[b, :n] = rng.uniform(low, high, n)
            self._velocity[b, :n] = self.speed * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        self._field[index] = self._evaluate(index)

    def step(self) -> None:
        """Move every peak by its velocity, reflecting at the domain edges, and rebuild the fields."""
        self._require_reset()
        if not self.dynamic:
            return
        moved = np.mod(self._centres + self._velocity, 2.0 * self.extent)
        self._velocity = np.where(moved > self.extent, -self._velocity, self._velocity)
        self._centres = self.extent - np.abs(self.extent - moved)
        self._field[:] = self._evaluate(np.arange(self.batch))

    def _evaluate(self, index: np.ndarray) -> np.ndarray:
        """Return the normalised (len(index), H, W) Shekel fields of lakes ``index``."""
        centres = self._centres[index].astype(np.float32)
        sq = (self._points[0] - centres[:, :, 0, None]) ** 2
        sq += (self._points[1] - centres[:, :, 1, None]) ** 2
        sq += self._widths[index][:, :, None]
        raw = np.zeros((len(index), self.shape[0] * self.shape[1]), dtype=np.float32)
        raw[:, self._cells] = (self._active[index][:, :, None] / sq).sum(axis=1)
        return normalise_over_water(raw.reshape(len(index), *self.shape), self.mask)
