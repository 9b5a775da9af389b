"""The coverage neighbourhood N(v): which cells an agent at v monitors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distpatrol.env.moves import DIRECTIONS


@dataclass(frozen=True, eq=False)
class Neighbourhood:
    """N(v) for every cell v as a fixed list of offsets and a per-cell validity table."""

    offsets: np.ndarray
    """(K, 2) int: (d_row, d_col) offsets within the square of half-width ceil(kappa)."""
    valid: np.ndarray
    """(H, W, K) bool: offset k of cell v is a water cell in N(v)."""
    size: np.ndarray
    """(H, W) int: |N(v)|, the number of cells monitored from v."""


def build_neighbourhood(mask: np.ndarray, kappa: float, metric: str) -> Neighbourhood:
    """N(v) = water cells within graph distance kappa over water ("graph") or a Euclidean disc ("euclidean")."""
    reach = int(np.floor(kappa))
    span = np.arange(-reach, reach + 1)
    offsets = np.stack(np.meshgrid(span, span, indexing="ij"), axis=-1).reshape(-1, 2)
    water_at = _shifted_water(mask, offsets)
    if metric == "euclidean":
        valid = water_at & ((offsets**2).sum(axis=1) <= kappa**2 + 1e-9)
    elif metric == "graph":
        valid = _graph_ball(mask, offsets, water_at, reach)
    else:
        raise ValueError(f"coverage metric must be 'graph' or 'euclidean', got {metric!r}")
    valid &= mask[:, :, None]
    valid.flags.writeable = False
    size = valid.sum(axis=2)
    size.flags.writeable = False
    return Neighbourhood(offsets=offsets, valid=valid, size=size)


def _shifted_water(mask: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(H, W, K): is cell v + offsets[k] water (False outside the map)."""
    h, w = mask.shape
    pad = int(np.abs(offsets).max()) if len(offsets) else 0
    padded = np.zeros((h + 2 * pad, w + 2 * pad), dtype=bool)
    padded[pad : pad + h, pad : pad + w] = mask
    out = np.empty((h, w, len(offsets)), dtype=bool)
    for k, (dr, dc) in enumerate(offsets):
        out[:, :, k] = padded[pad + dr : pad + dr + h, pad + dc : pad + dc + w]
    return out


def _graph_ball(mask: np.ndarray, offsets: np.ndarray, water_at: np.ndarray, reach: int) -> np.ndarray:
    """Offsets reachable from each cell in at most `reach` 8-connected unit moves over water."""
    index = {(int(r), int(c)): k for k, (r, c) in enumerate(offsets)}
    centre = index[(0, 0)]
    reached = np.zeros_like(water_at)
    reached[:, :, centre] = True
    # neighbours[k] lists the offsets one unit move away from offset k (inside the square)
    neighbours = [
        [index[(r + dr, c + dc)] for dr, dc in DIRECTIONS if (r + dr, c + dc) in index] for r, c in offsets
    ]
    for _ in range(reach):
        grown = reached.copy()
        for k, nbrs in enumerate(neighbours):
            grown[:, :, k] |= reached[:, :, nbrs].any(axis=2)
        reached = grown & water_at
    return reached
