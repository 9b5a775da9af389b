"""Seeded random lakes with lobes, islands and narrow channels, for tests and quick experiments."""

from __future__ import annotations

import numpy as np

from distpatrol.maps.errors import MapError
from distpatrol.maps.lake import Lake

MIN_SIDE = 8
"""Smallest grid side `random_lake` accepts."""

MAX_ATTEMPTS = 100
"""Draws `random_lake` makes before giving up on settings that leave too little water."""


def random_lake(
    seed: int,
    shape: tuple[int, int] = (32, 32),
    *,
    n_islands: int | None = None,
    channels: bool = True,
    water_fraction: tuple[float, float] = (0.45, 0.75),
) -> Lake:
    """A random lake, fully determined by ``seed`` and the other arguments.

    Water is the union of two to four random ellipses, thresholded so that a fraction
    drawn from ``water_fraction`` of the interior (the grid less its one-cell edge) is
    water. With ``channels`` one or two small ponds are opened in the land, each joined
    to the nearest water by a straight 1-2-cell-wide channel. Then ``n_islands`` land
    islands (default: 0-3, drawn) are carved where water surrounds them, and only the
    largest 8-connected water component is kept. The edge is always land and the result
    has at least ``min(30, interior // 2)`` water cells; attempts that come out smaller
    are redrawn from the same generator, and MapError is raised after `MAX_ATTEMPTS`.
    """
    rows, cols = int(shape[0]), int(shape[1])
    if rows < MIN_SIDE or cols < MIN_SIDE:
        raise MapError(f"random lake shape must be at least {MIN_SIDE}x{MIN_SIDE}, got {rows}x{cols}")
    low, high = water_fraction
    if not 0.0 < low <= high < 1.0:
        raise MapError(f"water_fraction must satisfy 0 < low <= high < 1, got {water_fraction}")
    if n_islands is not None and n_islands < 0:
        raise MapError(f"n_islands must be >= 0, got {n_islands}")
    if seed < 0:
        raise MapError(f"seed must be >= 0, got {seed}")
    rng = np.random.default_rng(seed)
    min_water = min(30, (rows - 2) * (cols - 2) // 2)
    for _ in range(MAX_ATTEMPTS):
        mask = _lobes(rng, rows, cols, rng.uniform(low, high))
        if channels:
            for _ in range(int(rng.integers(1, 3))):
                _add_pond(rng, mask, width=int(rng.integers(1, 3)))
        islands = int(rng.integers(0, 4)) if n_islands is None else n_islands
        for _ in range(islands):
            _carve_island(rng, mask)
        if np.count_nonzero(mask) >= min_water:
            lake = Lake(mask, name=f"random:{seed}:{rows}x{cols}").largest_component()
            if lake.n_water >= min_water:
                return lake
    raise MapError(
        f"random lake {seed}: no draw in {MAX_ATTEMPTS} reached {min_water} water cells "
        f"with water_fraction={water_fraction} and n_islands={n_islands}"
    )


def _lobes(rng: np.random.Generator, rows: int, cols: int, fraction: float) -> np.ndarray:
    """Interior cells in the top ``fraction`` of a field of random overlapping ellipses."""
    n_lobes = int(rng.integers(2, 5))
    y = (np.arange(rows)[:, None] + 0.5) / rows
    x = (np.arange(cols)[None, :] + 0.5) / cols
    field = np.full((rows, cols), -np.inf)
    centres = rng.uniform(0.2, 0.8, size=(n_lobes, 2))
    for cy, cx in centres:
        ry, rx = rng.uniform(0.1, 0.4, size=2)
        angle = rng.uniform(0.0, np.pi)
        cos, sin = np.cos(angle), np.sin(angle)
        u = ((x - cx) * cos + (y - cy) * sin) / rx
        v = ((y - cy) * cos - (x - cx) * sin) / ry
        field = np.maximum(field, 1.0 - np.sqrt(u * u + v * v))
    interior = field[1:-1, 1:-1]
    threshold = np.quantile(interior, 1.0 - fraction)
    mask = np.zeros((rows, cols), dtype=bool)
    mask[1:-1, 1:-1] = interior > threshold
    return mask


def _add_pond(rng: np.random.Generator, mask: np.ndarray, width: int) -> None:
    """Open a small pond in the land, at least one cell from the water, and a channel from it to the nearest water."""
    radius = rng.uniform(0.8, 2.5)
    reach = int(np.ceil(radius))
    room = ~mask
    for _ in range(reach + 2):
        room = _erode(room)
    candidates = np.flatnonzero(room)
    if candidates.size == 0:
        return
    centre = np.array(divmod(int(rng.choice(candidates)), mask.shape[1]))
    water = np.argwhere(mask)
    nearest = water[np.argmin(((water - centre) ** 2).sum(axis=1))]
    _set_disc(mask, centre, radius, True)
    _add_channel(mask, centre, nearest, width)


def _add_channel(mask: np.ndarray, start: np.ndarray, end: np.ndarray, width: int) -> None:
    """Open an 8-connected straight channel of ``width`` (1 or 2) cells from ``start`` to ``end`` (row, col)."""
    rows, cols = mask.shape
    steps = 2 * int(np.ceil(np.abs(end - start).max())) + 1
    points = np.rint(start + np.linspace(0.0, 1.0, steps)[:, None] * (end - start)).astype(int)
    if width == 2:
        across = (1, 0) if abs(end[1] - start[1]) > abs(end[0] - start[0]) else (0, 1)
        points = np.concatenate([points, points + across])
    r = np.clip(points[:, 0], 1, rows - 2)
    c = np.clip(points[:, 1], 1, cols - 2)
    mask[r, c] = True


def _carve_island(rng: np.random.Generator, mask: np.ndarray) -> None:
    """Turn a small disc to land where a ring of water at least one cell wide surrounds it."""
    radius = rng.uniform(0.8, max(1.2, min(mask.shape) / 12))
    room = mask
    for _ in range(int(np.ceil(radius)) + 1):
        room = _erode(room)
    candidates = np.flatnonzero(room)
    if candidates.size:
        centre = divmod(int(rng.choice(candidates)), mask.shape[1])
        _set_disc(mask, np.array(centre), radius, False)


def _set_disc(mask: np.ndarray, centre: np.ndarray, radius: float, value: bool) -> None:
    """Set the cells within Euclidean ``radius`` of ``centre`` (row, col); the disc must fit in the grid."""
    reach = int(np.ceil(radius))
    dr, dc = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    disc = dr * dr + dc * dc <= radius * radius
    mask[centre[0] + dr[disc], centre[1] + dc[disc]] = value


def _erode(mask: np.ndarray) -> np.ndarray:
    """Cells whose whole 3x3 neighbourhood is True (the edge row and column always False)."""
    out = np.zeros_like(mask)
    core = mask[1:-1, 1:-1].copy()
    for dr in (0, 1, 2):
        for dc in (0, 1, 2):
            core &= mask[dr : dr + mask.shape[0] - 2, dc : dc + mask.shape[1] - 2]
    out[1:-1, 1:-1] = core
    return out
