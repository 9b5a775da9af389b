"""The authors' static algae bloom (REFERENCE_SPEC §3.2): Gaussian particle clouds at their reset, binary occupancy, blurred."""

from __future__ import annotations

import numpy as np

from distpatrol.benchmarks.base import GridGroundTruth
from distpatrol.benchmarks.blur import GaussianBlur

BLOOMS = (1, 4)
"""Range of the number of blooms per lake (the authors' code; the paper says up to 6)."""
PARTICLES = (80, 99)
"""Range of the particles per bloom (the authors' code: 80 plus an integer in 0..19)."""
VARIANCE = (6.0, 10.0)
"""Range of the per-bloom variance of the particle cloud along each axis, in cells squared."""
BLUR_SIGMA = 0.8
"""Blur of the occupancy map, in cells."""


class ReferenceAlgaeBloomGroundTruth(GridGroundTruth):
    """Batched static fields as the authors' code draws them: the occupancy of 1-4 particle clouds, blurred.

    Each lake gets 1-4 blooms centred on distinct random water cells, each a 2-D isotropic Gaussian cloud
    of 80-99 particles with a variance drawn from [6, 10) cells squared per axis. A particle whose
    truncated cell lies off the grid or on land is dropped. The field is 1 on cells holding at least one
    particle, blurred by 0.8 cells and kept on water; it is not normalised, so its peak is below 1 when no
    cell is surrounded by occupied ones. Nothing moves: there is no warm-up and no dynamic variant (the
    authors' dynamic step deletes particles on north and west shores, a defect not reproduced here).
    """

    def __init__(self, mask: object, batch: int, *, dynamic: bool = False) -> None:
        """Set up B lakes on ``mask``; call ``reset`` before use."""
        if dynamic:
            raise ValueError("benchmark.algae_model=reference is static only; the dynamic algae bloom needs algae_model=paper")
        super().__init__(mask, batch, dynamic=False)
        self._water_cells = np.argwhere(self.mask)
        self._blur = GaussianBlur(self.shape, BLUR_SIGMA)
        self._blooms = np.zeros(self.batch, dtype=np.int64)

    @property
    def bloom_counts(self) -> np.ndarray:
        """Number of blooms of each lake, shape (B,)."""
        return self._blooms.copy()

    def reset(self, index: np.ndarray, seeds: np.ndarray) -> None:
        """Draw the blooms of lakes ``index`` from ``seeds`` and rasterise them."""
        index = self._check_reset(index, seeds)
        for b in index:
            self._field[b] = self._draw(self._rngs[b], b)

    def step(self) -> None:
        """No-op: the reference field is static."""
        self._require_reset()

    def _draw(self, rng: np.random.Generator, b: int) -> np.ndarray:
        """One lake's field from ``rng``: its clouds' occupancy, blurred, zero on land."""
        n = int(rng.integers(BLOOMS[0], BLOOMS[1] + 1))
        sites = self._water_cells[rng.choice(len(self._water_cells), n, replace=False)] + 0.5
        sizes = rng.integers(PARTICLES[0], PARTICLES[1] + 1, n)
        spread = np.sqrt(rng.uniform(*VARIANCE, n))
        pos = np.repeat(sites, sizes, axis=0) + np.repeat(spread, sizes)[:, None] * rng.standard_normal((int(sizes.sum()), 2))
        cells = np.trunc(pos).astype(np.int64)
        inside = ((cells >= 0) & (cells < np.array(self.shape))).all(axis=1)
        cells = cells[inside]
        cells = cells[self.mask[cells[:, 0], cells[:, 1]]]
        occupied = np.zeros(self.shape, dtype=np.float32)
        occupied[cells[:, 0], cells[:, 1]] = 1.0
        self._blooms[b] = n
        return self._blur(occupied) * self.mask
