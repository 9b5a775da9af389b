"""Placing the fleet: fixed or random start cells, validated against the lake."""

from __future__ import annotations

import numpy as np


class FleetPlacementError(ValueError):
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


def lattice_cells(water_cells: np.ndarray, spacing: int) -> np.ndarray:
    """The water cells of the spacing-lattice class (row % spacing, col % spacing) holding the most water."""
    classes = (water_cells[:, 0] % spacing) * spacing + water_cells[:, 1] % spacing
    best = np.bincount(classes, minlength=spacing * spacing).argmax()
    return water_cells[classes == best]
