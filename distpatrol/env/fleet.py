"""Placing the fleet: fixed or random start cells, validated against the lake."""

from __future__ import annotations

import numpy as np

from distpatrol.env.moves import MoveTable
from distpatrol.errors import InputError


class FleetPlacementError(InputError):
    """The fleet cannot be placed on this lake as asked."""


def check_fixed_starts(mask: np.ndarray, starts: np.ndarray, d_safe: float, lake_name: str) -> None:
    """Raise FleetPlacementError when a fixed start is off the map, on land, or too close to another."""
    h, w = mask.shape
    for i, (r, c) in enumerate(starts):
        if not (0 <= r < h and 0 <= c < w):
            raise FleetPlacementError(f"start position {i} ({r}, {c}) is outside the {h}x{w} map {lake_name!r}")
        if not mask[r, c]:
            raise FleetPlacementError(f"start position {i} ({r}, {c}) is on land in map {lake_name!r}")
    for i in range(len(starts)):
        for j in range(i):
            dist = float(np.hypot(*(starts[i] - starts[j])))
            if dist < d_safe:
                raise FleetPlacementError(
                    f"start positions {j} and {i} are {dist:.2f} cells apart, closer than d_safe = {d_safe}"
                )


def random_starts(
    water_cells: np.ndarray, n_agents: int, separation: float, rng: np.random.Generator, lake_name: str
) -> np.ndarray:
    """Draw n_agents distinct water cells pairwise at least `separation` apart: (N, 2) int16."""
    if len(water_cells) < n_agents:
        raise FleetPlacementError(
            f"cannot place {n_agents} agents on map {lake_name!r}: it has only {len(water_cells)} water cells"
        )
    for _ in range(64):
        order = rng.permutation(len(water_cells))
        chosen: list[np.ndarray] = []
        for idx in order[: 64 * n_agents]:
            cell = water_cells[idx]
            if all(np.hypot(*(cell - other)) >= separation for other in chosen):
                chosen.append(cell)
                if len(chosen) == n_agents:
                    return np.asarray(chosen, dtype=np.int16)
    raise FleetPlacementError(
        f"cannot place {n_agents} agents at least {separation} cells apart on map {lake_name!r} "
        f"({len(water_cells)} water cells): lower env.start_separation/env.d_safe or env.n_agents"
    )


def lattice_cells(moves: MoveTable, water_cells: np.ndarray) -> np.ndarray:
    """The water cells of the largest part of the lattice of whole moves: from any of them, every other is reachable.

    A whole move keeps a cell's class (row, col) mod movement_length, and a channel narrower than
    one move can split a class further, so parts are found by propagating the smallest index
    along complete moves (which are symmetric) until nothing changes.
    """
    index = np.full(moves.complete.shape[:2], -1, dtype=np.int64)
    index[water_cells[:, 0], water_cells[:, 1]] = np.arange(len(water_cells))
    landing = moves.landing[water_cells[:, 0], water_cells[:, 1]].astype(np.int64)  # (M, 8, 2)
    complete = moves.complete[water_cells[:, 0], water_cells[:, 1]]
    label = np.arange(len(water_cells))
    hop = np.where(complete, index[landing[..., 0], landing[..., 1]], label[:, None])  # (M, 8): itself where blocked
    while True:
        lower = np.minimum(label, label[hop].min(axis=1))
        lower = lower[lower]  # jump to the label's own label: still a cell of the same part
        if (lower == label).all():
            return water_cells[label == np.bincount(label).argmax()]
        label = lower
