"""The `Lake` navigation grid: a boolean water mask plus its georeference."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from distpatrol.maps.errors import MapError


@dataclass(frozen=True, eq=False)
class Lake:
    """A lake rasterised on square cells; ``mask[row, col]`` is True on navigable water.

    Rows run north to south and columns west to east. ``origin`` is the position,
    in projected metres (x east, y north), of the top-left (north-west) corner of
    cell (0, 0), so the centre of cell (r, c) lies at
    ``(origin[0] + (c + 0.5) * cell_size_m, origin[1] - (r + 0.5) * cell_size_m)``.
    The mask is copied on construction and stored read-only.
    """

    mask: np.ndarray
    cell_size_m: float = 80.0
    name: str = "lake"
    origin: tuple[float, float] = field(default=(0.0, 0.0))

    def __post_init__(self) -> None:
        """Validate the mask and freeze a private boolean copy of it."""
        mask = np.array(self.mask, dtype=bool, copy=True)
        if mask.ndim != 2:
            raise MapError(f"{self.name}: the mask must be 2-D, got shape {mask.shape}")
        if not mask.any():
            raise MapError(f"{self.name}: no water cells")
        cell = float(self.cell_size_m)
        if not np.isfinite(cell) or cell <= 0.0:
            raise MapError(f"{self.name}: cell_size_m must be positive, got {self.cell_size_m!r}")
        mask.flags.writeable = False
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "cell_size_m", cell)
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

    @property
    def shape(self) -> tuple[int, int]:
        """Grid size as (rows, cols)."""
        return self.mask.shape

    @property
    def n_water(self) -> int:
        """Number of navigable cells."""
        return int(np.count_nonzero(self.mask))

    @cached_property
    def water_cells(self) -> np.ndarray:
        """Read-only (K, 2) int array of the water cells' (row, col), in row-major order."""
        cells = np.argwhere(self.mask).astype(np.int64)
        cells.flags.writeable = False
        return cells

    def largest_component(self) -> Lake:
        """A lake keeping only the largest 8-connected water component (first found on ties)."""
        keep = largest_component_mask(self.mask)
        return Lake(keep, cell_size_m=self.cell_size_m, name=self.name, origin=self.origin)

    def __repr__(self) -> str:
        """Short summary without the mask values."""
        return (
            f"Lake(name={self.name!r}, shape={self.shape}, n_water={self.n_water}, "
            f"cell_size_m={self.cell_size_m}, origin={self.origin})"
        )


def largest_component_mask(mask: np.ndarray) -> np.ndarray:
    """Boolean mask of the largest 8-connected True component of ``mask`` (row-major first on ties)."""
    rows, cols = mask.shape
    width = cols + 2
    padded = np.zeros((rows + 2, width), dtype=bool)
    padded[1:-1, 1:-1] = mask
    unseen = bytearray(padded.ravel().tobytes())
    offsets = (-width - 1, -width, -width + 1, -1, 1, width - 1, width, width + 1)
    best: list[int] = []
    for start in np.flatnonzero(padded).tolist():
        if not unseen[start]:
            continue
        unseen[start] = 0
        component = [start]
        for cell in component:
            for step in offsets:
                nxt = cell + step
                if unseen[nxt]:
                    unseen[nxt] = 0
                    component.append(nxt)
        if len(component) > len(best):
            best = component
    keep = np.zeros(padded.size, dtype=bool)
    keep[best] = True
    return keep.reshape(padded.shape)[1:-1, 1:-1]
