"""Naive one-cell-at-a-time reference computations that the vectorized environment must match."""

from __future__ import annotations

from collections import deque

import numpy as np

from distpatrol.env.moves import DIRECTIONS


def naive_move(mask: np.ndarray, start, action: int, length: int):
    """Walk a move one unit step at a time; returns the landing cell and the cells entered."""
    h, w = mask.shape
    r, c = int(start[0]), int(start[1])
    dr, dc = DIRECTIONS[action]
    entered = []
    for _ in range(length):
        nr, nc = r + dr, c + dc
        if not (0 <= nr < h and 0 <= nc < w) or not mask[nr, nc]:
            break
        if dr and dc and not mask[nr, c] and not mask[r, nc]:
            break
        r, c = nr, nc
        entered.append((r, c))
    return (r, c), entered


def naive_neighbourhood(mask: np.ndarray, cell, kappa: float, metric: str) -> set:
    """N(v) by breadth-first search over 8-connected water (graph) or by a Euclidean disc."""
    h, w = mask.shape
    r0, c0 = int(cell[0]), int(cell[1])
    if metric == "euclidean":
        reach = int(np.floor(kappa))
        return {
            (r, c)
            for r in range(r0 - reach, r0 + reach + 1)
            for c in range(c0 - reach, c0 + reach + 1)
            if 0 <= r < h and 0 <= c < w and mask[r, c] and (r - r0) ** 2 + (c - c0) ** 2 <= kappa**2 + 1e-9
        }
    reach = int(np.floor(kappa))
    seen = {(r0, c0): 0}
    queue = deque([(r0, c0)])
    while queue:
        r, c = queue.popleft()
        if seen[(r, c)] == reach:
            continue
        for dr, dc in DIRECTIONS:
            nr, nc = r + dr, c + dc
            if abs(nr - r0) > reach or abs(nc - c0) > reach:
                continue
            if 0 <= nr < h and 0 <= nc < w and mask[nr, nc] and (nr, nc) not in seen:
                seen[(nr, nc)] = seen[(r, c)] + 1
                queue.append((nr, nc))
    return set(seen)


def sampled_min_separation(before: np.ndarray, after: np.ndarray, instants: int = 101) -> np.ndarray:
    """(B,) smallest distance between any two agents over a step, agents moving straight from `before` to `after` (B, N, 2), sampled at `instants` times."""
    t = np.linspace(0.0, 1.0, instants)[:, None, None, None]
    pos = before[None].astype(np.float64) + t * (after[None].astype(np.float64) - before[None])  # (T, B, N, 2)
    gap = np.linalg.norm(pos[:, :, :, None, :] - pos[:, :, None, :, :], axis=-1)  # (T, B, N, N)
    n = before.shape[1]
    gap[..., np.arange(n), np.arange(n)] = np.inf
    return gap.min(axis=(0, 2, 3))
