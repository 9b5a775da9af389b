"""Compiled value checks of decoded arrays (numba): one pass over an array where numpy takes several calls.

Each numpy call costs microseconds on small arrays, as much as these whole passes; the codec runs them
on every decoded message. They take the wire arrays as decoded (read-only, little-endian: the hosts
we run on are). The first call of each compiles, or loads numba's cache: `Codec.warm_up` does that.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from distpatrol.unowned import unowned as _unowned

#: What cells_fault and step_batch_fault return: OK, or the first array (in this order) with a bad value.
OK, POSITIONS, TRAIL, LAKES, ACTIONS, REWARDS = range(6)
#: _canonical_step_fault's further codes: a bool byte other than 0 and 1 in one of the four bool arrays.
ACTIVE_BOOL, FIRST_BOOL, TERMINATED_BOOL, VALID_BOOL = range(6, 10)
#: _canonical_step_fault's further codes: not the layout's constant bytes, or a prefix of them (cut short); or its
#: constant bytes but for those of some dtype strings, ASCII (LOOSE: the message has the layout's msgpack structure).
NOT_CANONICAL, TRUNCATED, LOOSE = 10, 11, 12
#: Rows of _canonical_step_fault's `spans`: where each array's bytes sit in the message.
SPAN_LAKES, SPAN_FIRST, SPAN_POSITIONS, SPAN_ACTIVE, SPAN_TRAIL, SPAN_ACTIONS, SPAN_REWARDS, SPAN_TERMINATED, SPAN_VALID = range(9)


@numba.njit(cache=True, nogil=True)
def _canonical_step_fault(message, template, loose, pieces, spans, height, width, max_lakes):  # pragma: no cover
    """Check a StepBatch message in one canonical layout straight from its bytes; a code as the msgpack path meets it.

    `template` holds the layout's constant bytes and `loose` marks those that may differ (a dtype
    string's); `pieces` rows are (offset in the message, start, stop in `template`) of each piece;
    `spans` rows (start, stop) of the arrays' bytes (SPAN_* order, little-endian). Returns
    NOT_CANONICAL where a constant byte differs, TRUNCATED for a prefix of the constants shorter than
    the layout (never reading past `data`), LOOSE where only masked bytes differ (and are ASCII), else
    the field-by-field order's first fault: the state's active bools; then the cells, lakes and
    actions before first's bools; the rewards before terminated's and valid's. The helpers get
    unowned views (`_unowned`) of the message and the constants.
    """
    data, template, loose = _unowned(message), _unowned(template), _unowned(loose)
    pieces, spans = _unowned(pieces), _unowned(spans)
    if _touch(data, pieces, spans) == -1:  # never (a sum of bytes): the test keeps the compiler from dropping the loads
        return NOT_CANONICAL
    fault = _consts_fault(data, template, loose, pieces)
    if fault != OK:
        return fault
    if spans[SPAN_VALID, 1] > len(data):
        return TRUNCATED
    if not _bools(data, spans[SPAN_ACTIVE]):
        return ACTIVE_BOOL
    fault = _cells_fault_at(data, spans[SPAN_POSITIONS], spans[SPAN_TRAIL], height, width)
    if fault == OK and not _distinct_below_at(data, spans[SPAN_LAKES], max_lakes):
        fault = LAKES
    if fault == OK and not _actions_within_at(data, spans[SPAN_ACTIONS]):
        fault = ACTIONS
    if not _bools(data, spans[SPAN_FIRST]):
        return fault if fault != OK else FIRST_BOOL
    if fault == OK and not _finite_f4_at(data, spans[SPAN_REWARDS]):
        fault = REWARDS
    if not _bools(data, spans[SPAN_TERMINATED]):
        return fault if fault != OK else TERMINATED_BOOL
    if not _bools(data, spans[SPAN_VALID]):
        return fault if fault != OK else VALID_BOOL
    return fault


@numba.njit(cache=True, nogil=True)
def _canonical_priorities_fault(message, template, loose, pieces, spans):  # pragma: no cover - compiled
    """_canonical_step_fault for a priority update (spans: index, generation, priorities): NOT_CANONICAL, TRUNCATED,
    LOOSE, else the msgpack path's first fault: INDEX (one below 0), NON_FINITE or NEGATIVE priorities, GENERATION."""
    data, spans = _unowned(message), _unowned(spans)
    fault = _consts_fault(data, _unowned(template), _unowned(loose), _unowned(pieces))
    if fault != OK:
        return fault
    if spans[2, 1] > len(data):
        return TRUNCATED
    if not _nonnegative_i8_at(data, spans[0]):
        return INDEX
    fault = _priorities_fault_at(data, spans[2])
    if fault != OK:
        return fault
    if not _nonnegative_i8_at(data, spans[1]):
        return GENERATION
    return OK


@numba.njit(cache=True, nogil=True)
def _priorities_fault_at(data, span):  # pragma: no cover - compiled
    """priorities_fault over the little-endian float64s in data[span]."""
    negative = False
    for i in range(span[0], span[1], 8):  # float64: exponent bits all ones, or the sign of a non-zero
        if data[i + 7] & 0x7F == 0x7F and data[i + 6] & 0xF0 == 0xF0:
            return NON_FINITE
        if data[i + 7] & 0x80:
            magnitude = data[i + 7] & 0x7F
            for b in range(7):
                magnitude |= data[i + b]
            negative = negative or magnitude != 0
    return NEGATIVE if negative else OK


@numba.njit(cache=True, nogil=True)
def _touch(data, pieces, spans):  # pragma: no cover - compiled
    """Load one byte of every cache line that the checks will read, with no branch between the loads, so that the
    memory fetches them all at once rather than one miss after another; returns their sum, for the caller to test."""
    n, acc = len(data), 0
    if n == 0:
        return 0
    for p in range(pieces.shape[0]):
        acc += data[max(min(pieces[p, 0], n - 1), 0)]
    for s in range(spans.shape[0]):
        for i in range(min(spans[s, 0], n), min(spans[s, 1], n), 64):
            acc += data[i]
    return acc


@numba.njit(cache=True, nogil=True)
def _consts_fault(data, template, loose, pieces):  # pragma: no cover - compiled
    """OK where data holds the constant pieces (rows: offset in data, start, stop in template), NOT_CANONICAL where a
    byte differs, TRUNCATED where data ends inside them (never reading past it), LOOSE where only bytes that `loose`
    marks differ, each one ASCII."""
    n = len(data)
    fault = OK
    for p in range(pieces.shape[0]):
        at, start, stop = pieces[p, 0], pieces[p, 1], pieces[p, 2]
        for j in range(stop - start):
            if at + j >= n:
                return TRUNCATED
            if data[at + j] != template[start + j]:
                if not loose[start + j] or data[at + j] >= 0x80:
                    return NOT_CANONICAL
                fault = LOOSE
    return fault


@numba.njit(cache=True, nogil=True)
def _nonnegative_i8_at(data, span):  # pragma: no cover - compiled
    """Whether no little-endian int64 in data[span] is negative (its top bit set)."""
    for i in range(span[0] + 7, span[1], 8):
        if data[i] & 0x80:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _actions_within_at(data, span):  # pragma: no cover - compiled
    """Whether the int8 actions in data[span] are in -1..7 (bytes 0..7 and 255)."""
    for i in range(span[0], span[1]):
        if 7 < data[i] < 255:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _finite_f4_at(data, span):  # pragma: no cover - compiled
    """Whether no little-endian float32 in data[span] is NaN or infinite (exponent bits all ones)."""
    for i in range(span[0], span[1], 4):
        if data[i + 3] & 0x7F == 0x7F and data[i + 2] & 0x80:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _bools(data, span):  # pragma: no cover - compiled
    """Whether every byte of data[span] is 0 or 1."""
    for i in range(span[0], span[1]):
        if data[i] > 1:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _cells_fault_at(data, positions, trail, height, width):  # pragma: no cover - compiled
    """cells_fault over the (row, col) int16 pairs in data[positions] and data[trail]."""
    if _off_map(data, positions, height, width, False):
        return POSITIONS
    if _off_map(data, trail, height, width, True):
        return TRAIL
    return OK


@numba.njit(cache=True, nogil=True)
def _off_map(data, span, height, width, none_allowed):  # pragma: no cover - compiled
    """Whether a (row, col) little-endian int16 pair in data[span] lies off the map, (-1, -1) aside when
    `none_allowed`.

    Each pair is read as one uint32 (row in the low half: native order is little-endian wherever Numba
    runs), each half as unsigned (a negative int16 is >= 32768, so off any map), with no early exit,
    so that the loop is vectorized.
    """
    pairs = data[span[0] : span[0] + (span[1] - span[0]) // 4 * 4].view(np.uint32)
    h, w, strict = np.uint32(height), np.uint32(width), not none_allowed
    off = False
    for i in range(len(pairs)):
        pair = pairs[i]
        off |= (((pair & np.uint32(0xFFFF)) >= h) | ((pair >> np.uint32(16)) >= w)) & (
            strict | (pair != np.uint32(0xFFFFFFFF))
        )
    return off


#: Up to this many values, _distinct_below_at compares them pairwise (no table of `high` flags to clear).
_PAIRWISE = 64


@numba.njit(cache=True, nogil=True)
def _distinct_below_at(data, span, high):  # pragma: no cover - compiled
    """distinct_below over the little-endian int64s in data[span]."""
    values = data[span[0] : span[0] + (span[1] - span[0]) // 8 * 8].view(np.uint64)
    top = np.uint64(high)  # a negative int64 is a uint64 >= 2**63
    if len(values) <= _PAIRWISE:
        for i in range(len(values)):
            if values[i] >= top:
                return False
            for j in range(i):
                if values[j] == values[i]:
                    return False
        return True
    seen = np.zeros(high, np.bool_)
    for value in values:
        if value >= top or seen[value]:
            return False
        seen[value] = True
    return True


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


#: What priorities_fault returns beside OK: a NaN or infinite priority, or (all finite) a negative one;
#: _canonical_priorities_fault's also: a negative index or generation.
NON_FINITE, NEGATIVE, INDEX, GENERATION = 1, 2, 3, 4


@numba.njit(cache=True, nogil=True)
def priorities_fault(values):  # pragma: no cover - compiled
    """OK, NON_FINITE (a NaN or infinite value anywhere) or NEGATIVE (every value finite, one below 0)."""
    fault = OK
    for value in values:
        if not math.isfinite(value):
            return NON_FINITE
        if value < 0.0:
            fault = NEGATIVE
    return fault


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
def distinct_below(values, high):  # pragma: no cover - compiled
    """Whether the values of a 1-d integer array are distinct and in [0, high)."""
    ordered = np.sort(values)
    if ordered.size and (ordered[0] < 0 or ordered[-1] >= high):
        return False
    for i in range(1, ordered.size):
        if ordered[i] == ordered[i - 1]:
            return False
    return True
