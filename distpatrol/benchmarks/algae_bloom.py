"""Algae-bloom benchmark (paper §5.1): particle clouds moved by wind, a lake current and diffusion, kept on water."""

from __future__ import annotations

import numpy as np

from distpatrol.benchmarks.base import GridGroundTruth
from distpatrol.benchmarks.blur import GaussianBlur, gaussian_blur, normalise_over_water

BLOOM_SIGMA = (2.4, 3.2)
"""Range of the per-bloom standard deviation of the initial Gaussian particle cloud, in cells (authors' values)."""
WIND_SPEED = (0.1, 0.6)
"""Range of the per-lake wind speed, in cells per unit time (times ``wind_weight``)."""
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
    """Return the (H*W, 2) push of size ``strength`` into the water on water cells with a land 8-neighbour, else 0."""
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
    """Batched algae-bloom fields: 1..max_blooms Gaussian particle clouds moved on the water by Euler steps of dt.

    Velocity of a particle (cells per unit time) = wind_weight * v_w + current_weight * v_c + random_weight * v_r
    + shore push, where v_w is the lake's wind (speed in WIND_SPEED, random direction, fixed per episode), v_c a
    rotation about a jittered water centroid (speed in CURRENT_SPIN, solid body inside CURRENT_CORE), v_r a
    uniform vector in [-sqrt(3), sqrt(3))^2 (unit variance per axis) drawn anew per particle and tick
    (diffusion), and the shore push ``shore_force`` points into the water on water cells next to land. With
    the defaults, 200 ticks of dt = 0.05 (10 time units) carry a bloom 1-6 cells with the wind and 5-10 cells
    along the current (outside its core), and spread it by ~1.4 cells per axis. A move that would still end
    on land is rejected (the particle keeps its place; the grid's edge acts as a wall) and counted in
    ``rejected_moves``; no particle is ever removed. The field is the square root of the per-cell particle
    count (so a pile-up against a shore does not wash out the other blooms), blurred by ``blur_sigma`` cells
    and normalised to [0, 1] over the water. Each reset runs a random number of warm-up ticks in
    ``warmup_steps``; a static lake then stays frozen, a dynamic one moves once per ``step()``.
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
        current_weight: float = 1.0,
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
        self._blur = GaussianBlur(self._field.shape, self.blur_sigma)
        self._raw = np.zeros(self._field.shape, dtype=np.float32)
        self._water_cells = np.argwhere(self.mask)
        self._push = (self.dt * shore_push(self.mask, float(shore_force))).T.astype(np.float32)
        self._upper = np.nextafter(np.array(self.shape, dtype=np.float32), 0)[:, None]
        self._noise_scale = np.float32(2.0 * np.sqrt(3.0) * self.dt * self.random_weight)
        self._wind = np.zeros((2, self.batch))
        self._centre = np.zeros((2, self.batch))
        self._spin = np.zeros(self.batch)
        self._blooms = np.zeros(self.batch, dtype=np.int64)
        self._rejected = np.zeros(self.batch, dtype=np.int64)
        self._clouds: list[tuple[np.ndarray, np.ndarray, np.ndarray, int] | None] = [None] * self.batch
        empty = np.zeros((2, 0), dtype=np.float32)
        self._assemble([empty] * self.batch, [np.zeros(0, dtype=np.int32)] * self.batch)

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
        """Moves rejected for ending on land, per lake since its reset (warm-up included), shape (B,)."""
        return self._rejected.copy()

    def particles(self, b: int) -> np.ndarray:
        """Return the (n_b, 2) float (row, col) positions of lake ``b``'s particles, in cells."""
        return self._pos[:, self._offsets[b] : self._offsets[b + 1]].T.copy()

    def reset(self, index: np.ndarray, seeds: np.ndarray) -> None:
        """Seed blooms, wind and current of lakes ``index`` from ``seeds``, then run their warm-up ticks."""
        index = self._check_reset(index, seeds)
        spans = [slice(self._offsets[b], self._offsets[b + 1]) for b in range(self.batch)]
        positions = [self._pos[:, span] for span in spans]
        cells = [self._cell[span] for span in spans]
        for b in index:
            positions[b], cells[b] = self._seed_lake(b)
        self._assemble(positions, cells)
        self._rasterise()

    def step(self) -> None:
        """Advance every particle of every lake by one tick of ``dt`` and rebuild the fields; no-op when static."""
        self._require_reset()
        if not self.dynamic:
            return
        draws = [rng.random((2, n), dtype=np.float32) for rng, n in zip(self._rngs, self._counts)]
        noise = np.concatenate(draws, axis=1)
        self._pos, self._cell, on_water = self._advance(
            self._pos, self._cell, self._drift, self._pivot, self._gain, noise
        )
        if not on_water.all():
            self._rejected += np.bincount(self._lake[~on_water], minlength=self.batch)
        self._rasterise()

    def _seed_lake(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Draw lake ``b``'s blooms, wind and current from its generator, warm it up, return positions and cells."""
        rng = self._rngs[b]
        n_blooms = min(int(rng.integers(1, self.max_blooms + 1)), len(self._water_cells))
        sites = self._water_cells[rng.choice(len(self._water_cells), n_blooms, replace=False)] + 0.5
        sizes = rng.integers(self.particles_per_bloom[0], self.particles_per_bloom[1] + 1, n_blooms)
        sigmas = rng.uniform(*BLOOM_SIGMA, n_blooms)
        pos = self._place(np.repeat(sites.T, sizes, axis=1), np.repeat(sigmas, sizes), rng)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        self._wind[:, b] = rng.uniform(*WIND_SPEED) * np.array([np.cos(angle), np.sin(angle)])
        jitter = CURRENT_JITTER * np.array(self.shape) * rng.normal(size=2)
        self._centre[:, b] = self._water_cells.mean(axis=0) + 0.5 + jitter
        self._spin[b] = rng.uniform(*CURRENT_SPIN) * rng.choice([-1.0, 1.0])
        self._blooms[b] = n_blooms
        self._rejected[b] = 0
        ticks = int(rng.integers(self.warmup_steps[0], self.warmup_steps[1] + 1))
        self._clouds[b] = (sites, sizes, sigmas, ticks)
        return self._warm_up(b, pos, ticks)

    def _place(self, origin: np.ndarray, spread: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Draw (2, n) float32 particles around ``origin`` with per-particle ``spread``, redrawing those on land."""
        pos = (origin + spread * rng.standard_normal(origin.shape)).astype(np.float32)
        for _ in range(PLACEMENT_TRIES):
            off = ~self._on_water(pos)
            if not off.any():
                break
            pos[:, off] = origin[:, off] + spread[off] * rng.standard_normal((2, int(off.sum())))
        off = ~self._on_water(pos)
        pos[:, off] = origin[:, off]
        return pos

    def expected_field(self, b: int, draws: int, rng: np.random.Generator) -> np.ndarray:
        """Mean (H, W) float32 field of ``draws`` re-runs of static lake ``b``'s reset: its blooms, wind, current
        and warm-up kept, its particles drawn anew from ``rng``.

        This is E[field | the lake's hidden parameters], up to a Monte-Carlo error of Var/K over K
        draws: the estimate of an observer who knows how the lake was drawn but not where its
        particles went. An estimator that sees only samples knows less, except about particles near
        its samples, so this is a reference floor for importance models rather than a strict bound.
        """
        self._require_reset()
        if self.dynamic:
            raise ValueError("expected_field needs a static lake; a dynamic one moves after its reset")
        if draws < 1:
            raise ValueError(f"draws must be >= 1, got {draws}")
        sites, sizes, sigmas, ticks = self._clouds[b]
        origin = np.tile(np.repeat(sites.T, sizes, axis=1), draws)
        pos = self._place(origin, np.tile(np.repeat(sigmas, sizes), draws), rng)
        _, cell, _ = self._drive(b, pos, ticks, rng)
        fields = np.empty((draws, *self.shape), dtype=np.float32)
        run = np.repeat(np.arange(draws), int(sizes.sum())) * self.mask.size
        self._raster(run + cell, GaussianBlur(fields.shape, self.blur_sigma), fields, fields)
        return fields.mean(axis=0)

    def _warm_up(self, b: int, pos: np.ndarray, ticks: int) -> tuple[np.ndarray, np.ndarray]:
        """Run ``ticks`` ticks of lake ``b`` alone, with the same draws as ``step()``; return positions and cells."""
        pos, cell, rejected = self._drive(b, pos, ticks, self._rngs[b])
        self._rejected[b] += rejected
        return pos, cell

    def _drive(self, b: int, pos: np.ndarray, ticks: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, int]:
        """Move (2, n) particles ``ticks`` ticks in lake ``b``'s wind and current with noise from ``rng``; return
        positions, cells and the number of moves rejected."""
        drift, gain = self._drifts()[:, b : b + 1], self._gains()[b]
        pivot = self._centre[:, b : b + 1].astype(np.float32)
        cell, rejected = self._cell_of(pos), 0
        for _ in range(ticks):
            pos, cell, on_water = self._advance(pos, cell, drift, pivot, gain, rng.random(pos.shape, dtype=np.float32))
            rejected += pos.shape[1] - int(on_water.sum())
        return pos, cell, rejected

    def _assemble(self, positions: list[np.ndarray], cells: list[np.ndarray]) -> None:
        """Concatenate per-lake particles into the flat arrays the vectorised tick runs on."""
        self._counts = np.array([p.shape[1] for p in positions], dtype=np.intp)
        self._offsets = np.concatenate([[0], np.cumsum(self._counts)])
        self._pos = np.concatenate(positions, axis=1)
        self._cell = np.concatenate(cells)
        self._lake = np.repeat(np.arange(self.batch), self._counts)
        self._base = self._lake * self._water.size
        self._pivot = np.repeat(self._centre, self._counts, axis=1).astype(np.float32)
        self._gain = np.repeat(self._gains(), self._counts)
        self._drift = np.repeat(self._drifts(), self._counts, axis=1)

    def _gains(self) -> np.ndarray:
        """Per-lake current displacement per tick outside the solid-body core, float32 (B,)."""
        return (self.dt * self.current_weight * self._spin).astype(np.float32)

    def _drifts(self) -> np.ndarray:
        """Per-lake wind displacement per tick minus the mean of the uniform noise term, float32 (2, B)."""
        return (self.dt * self.wind_weight * self._wind - 0.5 * self._noise_scale).astype(np.float32)

    def _cell_of(self, pos: np.ndarray) -> np.ndarray:
        """Return the flat int32 index of the grid cell under each (2, n) position inside the grid."""
        rc = pos.astype(np.int32)
        return rc[0] * np.int32(self.shape[1]) + rc[1]

    def _on_water(self, pos: np.ndarray) -> np.ndarray:
        """Return whether each (2, n) position lies inside the grid on a water cell."""
        inside = ((pos >= 0) & (pos < np.array(self.shape)[:, None])).all(axis=0)
        return inside & self._water[self._cell_of(np.clip(pos, 0, self._upper))]

    def _advance(
        self,
        pos: np.ndarray,
        cell: np.ndarray,
        drift: np.ndarray,
        pivot: np.ndarray,
        gain: np.ndarray,
        noise: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One Euler tick of (2, n) positions on cells ``cell``; return new positions, cells and on-water mask."""
        offset = pos - pivot
        turn = gain / np.fmax(np.sqrt(offset[0] ** 2 + offset[1] ** 2), np.float32(CURRENT_CORE))
        moved = np.take(self._push, cell, axis=1)
        moved += drift
        moved += self._noise_scale * noise
        moved[0] -= turn * offset[1]
        moved[1] += turn * offset[0]
        moved += pos
        np.clip(moved, 0, self._upper, out=moved)
        moved_cell = self._cell_of(moved)
        on_water = np.take(self._water, moved_cell)
        return np.where(on_water, moved, pos), np.where(on_water, moved_cell, cell), on_water

    def _rasterise(self) -> None:
        """Rebuild the fields from the particles."""
        self._raster(self._base + self._cell, self._blur, self._raw, self._field)

    def _raster(self, flat: np.ndarray, blur: GaussianBlur, raw: np.ndarray, out: np.ndarray) -> None:
        """Write into ``out`` the fields of particles at flat (field x H*W + cell) indices ``flat``: the square root
        of the per-cell counts (in ``raw``), blurred, normalised over the water."""
        np.sqrt(np.bincount(flat, minlength=raw.size).reshape(raw.shape), out=raw)
        normalise_over_water(blur(raw, out=raw), self.mask, out=out)
