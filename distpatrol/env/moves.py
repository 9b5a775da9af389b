"""The 8 moves of the grid and their precomputed outcome from every cell of a lake."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: (d_row, d_col) of action k, heading k * 45 degrees: 0 south, 2 east, 4 north, 6 west.
DIRECTIONS = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)], dtype=np.int64)
N_ACTIONS = len(DIRECTIONS)


@dataclass(frozen=True, eq=False)
class MoveTable:
    """Where each action leads from each cell, with every crossed cell checked.

    A move crosses `length` cells one unit step at a time; it stops at the last water cell before
    land or the map edge (never a fractional position). A diagonal unit step is blocked when both of
    its side cells are land, so no move squeezes between two land cells.
    """

    landing: np.ndarray
    """(H, W, 8, 2) int16: final cell of the move, the last water cell reached."""
    travelled: np.ndarray
    """(H, W, 8) float32: distance covered in cells (1 per straight, sqrt 2 per diagonal unit step)."""
    complete: np.ndarray
    """(H, W, 8) bool: the whole move stays in water (a safe move)."""
    crossed: np.ndarray
    """(H, W, 8, L, 2) int16: cells entered by each unit step (the last reached cell repeats once blocked)."""
    crossed_valid: np.ndarray
    """(H, W, 8, L) bool: unit step i was actually made."""

    @property
    def length(self) -> int:
        """Unit steps per move."""
        return self.crossed.shape[3]


def build_move_table(mask: np.ndarray, length: int) -> MoveTable:
    """Precompute the outcome of every action from every cell of `mask` (True = water)."""
    h, w = mask.shape
    padded = np.zeros((h + 2, w + 2), dtype=bool)
    padded[1:-1, 1:-1] = mask
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    cur_r = np.broadcast_to(rows[:, :, None], (h, w, N_ACTIONS)).astype(np.int64)
    cur_c = np.broadcast_to(cols[:, :, None], (h, w, N_ACTIONS)).astype(np.int64)
    dr, dc = DIRECTIONS[:, 0], DIRECTIONS[:, 1]
    diagonal = (dr != 0) & (dc != 0)
    step_cost = np.where(diagonal, np.sqrt(2.0), 1.0)
    alive = np.broadcast_to(mask[:, :, None], (h, w, N_ACTIONS)).copy()
    travelled = np.zeros((h, w, N_ACTIONS), dtype=np.float64)
    crossed = np.zeros((h, w, N_ACTIONS, length, 2), dtype=np.int16)
    crossed_valid = np.zeros((h, w, N_ACTIONS, length), dtype=bool)
    for i in range(length):
        nr, nc = cur_r + dr, cur_c + dc
        ok = padded[nr + 1, nc + 1]
        side_blocked = diagonal & ~padded[nr + 1, cur_c + 1] & ~padded[cur_r + 1, nc + 1]
        ok &= ~side_blocked & alive
        cur_r = np.where(ok, nr, cur_r)
        cur_c = np.where(ok, nc, cur_c)
        travelled += np.where(ok, step_cost, 0.0)
        alive = ok
        crossed[..., i, 0] = cur_r
        crossed[..., i, 1] = cur_c
        crossed_valid[..., i] = ok
    table = MoveTable(
        landing=np.stack([cur_r, cur_c], axis=-1).astype(np.int16),
        travelled=travelled.astype(np.float32),
        complete=crossed_valid[..., -1].copy(),
        crossed=crossed,
        crossed_valid=crossed_valid,
    )
    for arr in vars(table).values():
        arr.flags.writeable = False
    return table
