"""Algae-bloom benchmark (paper §5.1): particle clouds moved by wind, a lake current and diffusion, kept on water."""

from __future__ import annotations

import numpy as np

from distpatrol.benchmarks.base import GridGroundTruth
from distpatrol.benchmarks.blur import gaussian_blur, normalise_over_water

BLOOM_SIGMA = (2.4, 3.2)
"""Range of the per-bloom standard deviation of the initial Gaussian particle cloud, in cells (authors' values)."""
WIND_SPEED = (0.2, 1.0)
"""Range of the per-lake wind speed, in cells per unit time (times ``wind_weight``)."""
WIND_VEER = 0.02
"""Per-tick random change of the wind vector, relative to its speed (~0.3 rad of veer over 200 ticks)."""
CURRENT_SPIN = (0.5, 1.0)
"""Range of the per-lake current speed away from its centre, in cells per unit time (times ``current_weight``)."""
CURRENT_CORE = 5.0
"""Radius in cells inside which the current turns as a solid body (speed grows linearly from the centre)."""
CURRENT_JITTER = 0.1
"""Standard deviation of the current centre around the water centroid, as a fraction of the map's height/width."""
SHORE_SIGMA = 1.0
"""Blur, in cells, of the water mask whose gradient gives the direction of the shore push."""
PLACEMENT_TRIES = 10
"""Redraws of an initial particle that fell on land before it is put at its bloom's centre."""


def shore_push(mask: np.ndarray, strength: float) -> np.ndarray:
    """Return the (H*W, 2) push, of size ``strength``, into the water on water cells with a land 8-neighbour; 0 elsewhere."""
    padded = np.pad(mask, 1)
    height, width = mask.shape
    near_land = np.zeros_like(mask)
    for dr in range(3):
        for dc in range(3):
            near_land |= ~padded[dr : dr + height, dc : dc + width]
    smooth = gaussian_blur(padded.astype(np.float64), SHORE_SIGMA)
    grad = np.stack(np.gradient(smooth), axis=-1)[1:-1, 1:-1]
    norm = np.sqrt((grad**2).sum(axis=-1, keepdims=True))
    push = np.where(norm > 1e-12, grad / np.where(norm > 1e-12, norm, 1.0), 0.0)
    return (strength * push * (mask & near_land)[..., None]).reshape(-1, 2)


class AlgaeBloomGroundTruth(GridGroundTruth):
    """Batched algae-bloom fields: 1..max_blooms Gaussian particle clouds advected on the water by Euler steps of ``dt``.

    Velocity of a particle (cells per unit time) = wind_weight * v_w + current_weight * v_c + random_weight * v_r
    + shore push, where v_w is the lake's wind (speed in WIND_SPEED, random direction, veering slowly), v_c a
    rotation about a jittered water centroid (speed in CURRENT_SPIN, solid body inside CURRENT_CORE), v_r a
    standard normal vector drawn anew per particle and tick (diffusion), and the shore push ``shore_force``
    points into the water on water cells next to land. With the defaults, 200 ticks of dt = 0.05 (10 time
    units) move a bloom 2-10 cells with the wind plus up to 5 along the current, and spread it by ~1.4 cells
    per axis. A move that would still end on land or off the grid is rejected (the particle keeps its cell)
    and counted in ``rejected_moves``; no particle is ever removed. The field is the per-cell particle count,
    blurred by ``blur_sigma`` cells and normalised to [0, 1] over the water. Each reset runs a random number of
    warm-up ticks in ``warmup_steps``; a static lake then stays frozen, a dynamic one moves once per ``step()``.
    """

    def __init__(
        self,
        mask: object,
        batch: int,
        *,
        max_blooms: int = 6,
        particles_per_bloom: tuple[int, int] = (80, 200),
        dt: float = 0.05,
        wind_weight: float = 1.0,
        current_weight: float = 0.5,
        random_weight: float = 2.0,
        shore_force: float = 4.0,
        warmup_steps: tuple[int, int] = (50, 300),
        dynamic: bool = False,
        blur_sigma: float = 0.8,
    ) -> None:
        """Set up B lakes on ``mask``; call ``reset`` before use."""
        super().__init__(mask, batch, dynamic=dynamic)
        if max_blooms < 1:
            raise ValueError(f"max_blooms must be >= 1, got {max_blooms}")
        if not 1 <= particles_per_bloom[0] <= particles_per_bloom[1]:
            raise ValueError(f"particles_per_bloom must satisfy 1 <= low <= high, got {particles_per_bloom}")
        if not 0 <= warmup_steps[0] <= warmup_steps[1]:
            raise ValueError(f"warmup_steps must satisfy 0 <= low <= high, got {warmup_steps}")
        self.max_blooms = int(max_blooms)
        self.particles_per_bloom = (int(particles_per_bloom[0]), int(particles_per_bloom[1]))
        self.dt = float(dt)
        self.wind_weight = float(wind_weight)
        self.current_weight = float(current_weight)
        self.random_weight = float(random_weight)
        self.warmup_steps = (int(warmup_steps[0]), int(warmup_steps[1]))
        self.blur_sigma = float(blur_sigma)
        self._water = self.mask.ravel()
        self._water_cells = np.argwhere(self.mask)
        self._push = shore_push(self.mask, float(shore_force))
        self._wind = np.zeros((self.batch, 2))
        self._wind_speed = np.zeros(self.batch)
        self._centre = np.zeros((self.batch, 2))
        self._spin = np.zeros(self.batch)
        self._blooms = np.zeros(self.batch, dtype=np.int64)
        self._rejected = np.zeros(self.batch, dtype=np.int64)
        self._assemble([np.zeros((0, 2))] * self.batch, [np.zeros(0, dtype=np.int64)] * self.batch)

    @property
    def bloom_counts(self) -> np.ndarray:
        """Number of blooms each lake started with, shape (B,)."""
        return self._blooms.copy()

    @property
    def particle_counts(self) -> np.ndarray:
        """Number of particles of each lake, constant between resets, shape (B,)."""
        return self._counts.copy()

    @property
    def rejected_moves(self) -> np.ndarray:
        """Particle moves rejected because they ended on land, per lake since its reset (warm-up included), shape (B,)."""
        return self._rejected.copy()

    def particles(self, b: int) -> np.ndarray:
        """Return the (n_b, 2) float (row, col) positions of lake ``b``'s particles, in cells."""
        return self._pos[self._offsets[b] : self._offsets[b + 1]].copy()

    def reset(self, index: np.ndarray, seeds: np.ndarray) -> None:
        """Seed blooms, wind and current of lakes ``index`` from ``seeds``, then run their warm-up ticks."""
        index, _ = self._check_reset(index, seeds)
        positions = [self.particles(b) for b in range(self.batch)]
        cells = [self._cell[self._offsets[b] : self._offsets[b + 1]] for b in range(self.batch)]
        for b in index:
            positions[b], cells[b] = self._seed_lake(b)
        self._assemble(positions, cells)
        self._rasterise()

    def step(self) -> None:
        """Advance every particle of every lake by one tick of ``dt`` and rebuild the fields; a no-op when static."""
        self._require_reset()
        if not self.dynamic:
            return
        draws = np.concatenate([rng.standard_normal((n + 1, 2)) for rng, n in zip(self._rngs, self._counts)])
        self._wind = self._veer(self._wind, self._wind_speed, draws[self._wind_rows])
        self._pos, self._cell, rejected = self._advance(
            self._pos, self._cell, self._lake, self._wind, self._centre, self._spin, draws[self._particle_rows]
        )
        self._rejected += np.bincount(self._lake[rejected], minlength=self.batch)
        self._rasterise()

    def _seed_lake(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Draw lake ``b``'s blooms, wind and current from its generator, warm it up, return positions and cells."""
        rng = self._rngs[b]
        n_blooms = min(int(rng.integers(1, self.max_blooms + 1)), len(self._water_cells))
        sites = self._water_cells[rng.choice(len(self._water_cells), n_blooms, replace=False)] + 0.5
        sizes = rng.integers(self.particles_per_bloom[0], self.particles_per_bloom[1] + 1, n_blooms)
        spread = np.repeat(rng.uniform(*BLOOM_SIGMA, n_blooms), sizes)[:, None]
        origin = np.repeat(sites, sizes, axis=0)
        pos = origin + spread * rng.standard_normal(origin.shape)
        for _ in range(PLACEMENT_TRIES):
            off = ~self._on_water(pos)[0]
            if not off.any():
                break
            pos[off] = origin[off] + spread[off] * rng.standard_normal((int(off.sum()), 2))
        off = ~self._on_water(pos)[0]
        pos[off] = origin[off]
        angle = rng.uniform(0.0, 2.0 * np.pi)
        self._wind_speed[b] = rng.uniform(*WIND_SPEED)
        self._wind[b] = self._wind_speed[b] * np.array([np.cos(angle), np.sin(angle)])
        self._centre[b] = self._water_cells.mean(axis=0) + 0.5 + CURRENT_JITTER * np.array(self.shape) * rng.normal(size=2)
        self._spin[b] = rng.uniform(*CURRENT_SPIN) * rng.choice([-1.0, 1.0])
        self._blooms[b] = n_blooms
        self._rejected[b] = 0
        return self._warm_up(b, pos, int(rng.integers(self.warmup_steps[0], self.warmup_steps[1] + 1)))

    def _warm_up(self, b: int, pos: np.ndarray, ticks: int) -> tuple[np.ndarray, np.ndarray]:
        """Run ``ticks`` ticks of lake ``b`` alone, with the same draws as ``step()``; return positions and cells."""
        rng, n = self._rngs[b], len(pos)
        lake = np.zeros(n, dtype=np.int64)
        wind, speed = self._wind[b : b + 1], self._wind_speed[b : b + 1]
        centre, spin = self._centre[b : b + 1], self._spin[b : b + 1]
        cell = self._on_water(pos)[1]
        for _ in range(ticks):
            draws = rng.standard_normal((n + 1, 2))
            wind = self._veer(wind, speed, draws[n:])
            pos, cell, rejected = self._advance(pos, cell, lake, wind, centre, spin, draws[:n])
            self._rejected[b] += int(rejected.sum())
        self._wind[b] = wind[0]
        return pos, cell

    def _assemble(self, positions: list[np.ndarray], cells: list[np.ndarray]) -> None:
        """Concatenate per-lake particles into the flat arrays the vectorised tick runs on."""
        self._counts = np.array([len(p) for p in positions], dtype=np.int64)
        self._offsets = np.concatenate([[0], np.cumsum(self._counts)])
        self._pos = np.concatenate(positions).reshape(-1, 2)
        self._cell = np.concatenate(cells).astype(np.int64)
        self._lake = np.repeat(np.arange(self.batch), self._counts)
        self._base = self._lake * self._water.size
        self._particle_rows = np.arange(len(self._lake)) + self._lake
        self._wind_rows = self._offsets[1:] + np.arange(self.batch)

    def _on_water(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return whether each (row, col) position lies on a water cell, and its flat cell index (0 when off the grid)."""
        height, width = self.shape
        cell = np.floor(pos).astype(np.int64)
        inside = (cell[:, 0] >= 0) & (cell[:, 0] < height) & (cell[:, 1] >= 0) & (cell[:, 1] < width)
        flat = np.where(inside, cell[:, 0] * width + cell[:, 1], 0)
        return inside & self._water[flat], flat

    def _advance(
        self,
        pos: np.ndarray,
        cell: np.ndarray,
        lake: np.ndarray,
        wind: np.ndarray,
        centre: np.ndarray,
        spin: np.ndarray,
        noise: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One Euler tick of particles at ``pos`` (on cells ``cell``) of lakes ``lake``; return positions, cells, rejected."""
        offset = pos - centre[lake]
        radius = np.sqrt((offset**2).sum(axis=1))
        swirl = (spin[lake] / np.maximum(radius, CURRENT_CORE))[:, None] * offset[:, ::-1] * np.array([-1.0, 1.0])
        velocity = (
            self.wind_weight * wind[lake]
            + self.current_weight * swirl
            + self.random_weight * noise
            + self._push[cell]
        )
        moved = pos + self.dt * velocity
        on_water, moved_cell = self._on_water(moved)
        rejected = ~on_water
        moved[rejected] = pos[rejected]
        moved_cell[rejected] = cell[rejected]
        return moved, moved_cell, rejected

    @staticmethod
    def _veer(wind: np.ndarray, speed: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """Turn each (L, 2) wind vector by a small random step, keeping its speed."""
        turned = wind + WIND_VEER * speed[:, None] * noise
        norm = np.sqrt((turned**2).sum(axis=1))
        return turned * (speed / np.where(norm > 0, norm, 1.0))[:, None]

    def _rasterise(self) -> None:
        """Rebuild the fields: per-cell particle counts, Gaussian blur, normalised over the water."""
        counts = np.bincount(self._base + self._cell, minlength=self.batch * self._water.size)
        blurred = gaussian_blur(counts.reshape(self._field.shape).astype(np.float32), self.blur_sigma)
        self._field = normalise_over_water(blurred, self.mask)
