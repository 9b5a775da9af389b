"""Compiled value checks of decoded arrays (numba): one pass over an array where numpy takes several calls.

Each numpy call costs microseconds on small arrays, as much as these whole passes; the codec runs them
on every decoded message. They take the wire arrays as decoded (read-only, little-endian: the hosts
we run on are). The first call of each compiles, or loads numba's cache: `Codec.warm_up` does that.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: What cells_fault and step_batch_fault return: OK, or the first array (in this order) with a bad value.
OK, POSITIONS, TRAIL, LAKES, ACTIONS, REWARDS = range(6)


@numba.njit(cache=True, nogil=True)
def step_batch_fault(positions, trail, height, width, lakes, max_lakes, actions, rewards):  # pragma: no cover
    """A StepBatch's checks in one call: cells_fault, then lakes distinct in [0, max_lakes), actions in [-1, 7]
    and finite rewards."""
    fault = cells_fault(positions, trail, height, width)
    if fault != OK:
        return fault
    if not distinct_below(lakes, max_lakes):
        return LAKES
    if not within(actions, -1, 7):
        return ACTIONS
    if not all_finite(rewards):
        return REWARDS
    return OK


@numba.njit(cache=True, nogil=True)
def cells_fault(positions, trail, height, width):  # pragma: no cover - compiled
    """OK, POSITIONS (one off the height x width map) or TRAIL (an entry neither on it nor (-1, -1)).

    Both are int16 arrays of (row, col) cells, shapes (..., 2).
    """
    cells = positions.reshape(-1)
    for i in range(0, cells.size, 2):
        row, col = cells[i], cells[i + 1]
        if row < 0 or row >= height or col < 0 or col >= width:
            return POSITIONS
    cells = trail.reshape(-1)
    for i in range(0, cells.size, 2):
        row, col = cells[i], cells[i + 1]
        if (row < 0 or row >= height or col < 0 or col >= width) and (row != -1 or col != -1):
            return TRAIL
    return OK


@numba.njit(cache=True, nogil=True)
def all_finite(values):  # pragma: no cover - compiled
    """Whether no value of a float array is NaN or infinite."""
    flat = values.reshape(-1)
    for i in range(flat.size):
        if not math.isfinite(flat[i]):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def within(values, low, high):  # pragma: no cover - compiled
    """Whether low <= every value <= high, for an integer array."""
    flat = values.reshape(-1)
    for i in range(flat.size):
        if flat[i] < low or flat[i] > high:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def spans_within(values, spans, low, high):  # pragma: no cover - compiled
    """Whether low <= values[i] <= high for every i in the [start, stop) rows of `spans` ((S, 2) int64)."""
    for s in range(spans.shape[0]):
        for i in range(spans[s, 0], spans[s, 1]):
            if values[i] < low or values[i] > high:
                return False
    return True


@numba.njit(cache=True, nogil=True)
def distinct_below(values, high):  # pragma: no cover - compiled
    """Whether the values of a 1-d integer array are distinct and in [0, high)."""
    ordered = np.sort(values)
    if ordered.size and (ordered[0] < 0 or ordered[-1] >= high):
        return False
    for i in range(1, ordered.size):
        if ordered[i] == ordered[i - 1]:
            return False
    return True
