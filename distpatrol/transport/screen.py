"""The receivers' one compiled call per message: a StepBatch or priority update judged in our layout, else skimmed.

A flood of refused messages costs what each call costs, so `step_batch` and `priorities` do in one
call what took several: the sender's header, the canonical layout's constants and values (`checks`),
and the skim of a message in any other layout (`skim`). A message with our layout's structure whose
dtype strings differ is judged from the layout's walk, without a walk of its own. They return codes;
the codec turns them into its batches and reasons, and refuses what it can on the first bytes before
calling them. Each takes few arguments (each costs the call): the message and one table of its
layout (`pack_layout`), which holds the codec's limits and arrays' specs too.
"""

from __future__ import annotations

import numba
import numpy as np

from distpatrol.transport import checks, skim

#: Codes beyond checks' and skim's: read in place (canonical); valid but in another layout (skim it for its
#: arrays); refused on the header as another worker's, or as a sequence number taken in already.
IN_PLACE, SKIMMED, WORKER, DUPLICATE = range(200, 204)
#: `worker` of `step_batch` that checks no sender.
ANY_WORKER = -1
#: The rows of a codec's `spec` (`pack_spec`): its limits first.
MAX_BYTES, VERSION, HEIGHT, WIDTH, MAX_LAKES, MAX_SAMPLE = range(6)
_N_LIMITS = 6
#: The kinds' strings, and the keys of the ints that end a canonical StepBatch (msgpack fixstr: tag, then bytes).
STEP_KIND = np.frombuffer(b"step_batch", dtype=np.uint8)
PRIORITIES_KIND = np.frombuffer(b"priorities", dtype=np.uint8)
_INT_KEYS = np.frombuffer(b"\xa6worker\xa3seq\xa7version", dtype=np.uint8)
_INT_KEY_ENDS = np.array([7, 11, 19], dtype=np.int64)
_INT64_MAX = np.uint64(2**63 - 1)
_N_FIELDS, _DIMS = len(skim.FIELDS), 4
#: The length of a codec's `spec`.
_SPEC = _N_LIMITS + (3 + _DIMS + 2) * _N_FIELDS


def pack_spec(limits: tuple[int, ...], dtypes: np.ndarray, shapes: np.ndarray, ndims: np.ndarray,
              itemsizes: np.ndarray) -> np.ndarray:
    """A codec's `spec`: its limits (in the order MAX_BYTES..MAX_SAMPLE), then skim.read's dtype strings (a row of 3
    bytes per field of skim.FIELDS), shapes past the rows (4 per field), ranks and item sizes, as one int64 array."""
    parts = [np.asarray(limits), dtypes.reshape(_N_FIELDS, 3), shapes.reshape(_N_FIELDS, _DIMS), ndims, itemsizes]
    return np.concatenate([np.asarray(part, dtype=np.int64).ravel() for part in parts])


@numba.njit(cache=True, nogil=True)
def unpack_spec(spec):  # pragma: no cover - compiled
    """(limits, dtypes, shapes, ndims, itemsizes): the views of `pack_spec`'s parts."""
    n, at = _N_FIELDS, _N_LIMITS
    dtypes = spec[at : at + 3 * n].reshape((n, 3))
    shapes = spec[at + 3 * n : at + (3 + _DIMS) * n].reshape((n, _DIMS))
    at += (3 + _DIMS) * n
    return spec[:_N_LIMITS], dtypes, shapes, spec[at : at + n], spec[at + n : at + 2 * n]


def pack_layout(spec: np.ndarray, end: int, pieces: np.ndarray, spans: np.ndarray, template: np.ndarray,
                mask: np.ndarray, walked: np.ndarray) -> np.ndarray:
    """A layout's table, all that `step_batch` or `priorities` takes besides the message, in one int64 array (each
    array argument costs the call): the codec's `spec`, where the layout's arrays end (-1: no layout), its constant
    pieces and its arrays' spans (as checks._canonical_step_fault takes them), its constant bytes and the mask of
    those that may differ (dtype strings), and what skim's walk finds in a message of it."""
    head = np.array([end, len(pieces), len(spans), len(template)], dtype=np.int64)
    parts = (spec, head, pieces, spans, template, mask, walked)
    return np.concatenate([np.asarray(part, dtype=np.int64).ravel() for part in parts])


@numba.njit(cache=True, nogil=True)
def _unpack_layout(table):  # pragma: no cover - compiled
    """(spec, end, pieces, spans, template, mask, walked): the views of `pack_layout`'s parts."""
    at = _SPEC
    end, n_pieces, n_spans, n_bytes = table[at], table[at + 1], table[at + 2], table[at + 3]
    at += 4
    pieces = table[at : at + 3 * n_pieces].reshape((n_pieces, 3))
    at += 3 * n_pieces
    spans = table[at : at + 2 * n_spans].reshape((n_spans, 2))
    at += 2 * n_spans
    template, mask = table[at : at + n_bytes], table[at + n_bytes : at + 2 * n_bytes]
    return table[:_SPEC], end, pieces, spans, template, mask, table[at + 2 * n_bytes :]


@numba.njit(cache=True, nogil=True)
def step_batch(message, worker, next_seq, layout):  # pragma: no cover - compiled
    """(code, which, worker, seq, version) of a received StepBatch within the size limit, judged in the order of the
    msgpack path.

    `layout` is the table (`pack_layout`) of the canonical layout of the message's row count, or one
    whose end is -1 where the message does not start as one. With `worker` not ANY_WORKER, a message
    whose header reads another worker's id (WORKER) or a sequence number in (0, next_seq)
    (DUPLICATE) is refused on it, before its arrays are looked at. Codes: IN_PLACE (with the ints), a
    value fault of the canonical check (checks codes, with the ints), TRUNCATED (a prefix of the
    layout), SKIMMED, else skim.read's (code, which).
    """
    data = np.frombuffer(message, np.uint8)
    spec, end, pieces, spans, template, mask, walked = _unpack_layout(layout)
    limits, dtypes, shapes, ndims, itemsizes = unpack_spec(spec)
    height, width, max_lakes = limits[HEIGHT], limits[WIDTH], limits[MAX_LAKES]
    if end >= 0:
        ok, w, s, v, at_w, at_s, at_v = _ints(data, end)
        if ok and worker != ANY_WORKER:
            if w != worker:
                return WORKER, -1, w, s, v
            if 0 < s < next_seq:
                return DUPLICATE, -1, w, s, v
        fault = checks._canonical_step_fault(data, template, mask, pieces, spans, height, width, max_lakes)
        if fault == checks.TRUNCATED:
            return fault, -1, 0, 0, 0
        if ok and fault == checks.LOOSE:  # the layout's structure: its walk, with this message's ints
            info = walked.copy()
            info[skim._WORKER], info[skim._SEQ], info[skim._VERSION] = at_w, at_s, at_v
            code, which = skim._judge(data, info, 0, STEP_KIND, dtypes, shapes, ndims, itemsizes, limits[VERSION],
                                      height, width, max_lakes)
            return (SKIMMED if code == checks.OK else code), which, 0, 0, 0
        if ok and fault != checks.NOT_CANONICAL:  # without the ints, the msgpack path's order: skimmed
            return (IN_PLACE if fault == checks.OK else fault), -1, w, s, v
    code, which, _ = skim.read(data, limits[MAX_BYTES], STEP_KIND, dtypes, shapes, ndims, itemsizes, limits[VERSION],
                               height, width, max_lakes)
    return (SKIMMED if code == checks.OK else code), which, 0, 0, 0


@numba.njit(cache=True, nogil=True)
def priorities(message, layout):  # pragma: no cover - compiled
    """(code, which) of a received priority update within the size limit: `step_batch`'s order and codes without a
    sender or ints (the value faults those of checks._canonical_priorities_fault)."""
    data = np.frombuffer(message, np.uint8)
    spec, end, pieces, spans, template, mask, walked = _unpack_layout(layout)
    limits = spec[:_N_LIMITS]
    if end >= 0:
        fault = checks._canonical_priorities_fault(data, template, mask, pieces, spans)
        if fault == checks.TRUNCATED:
            return fault, -1
        if len(data) == end and fault == checks.LOOSE:  # the layout's structure: its walk
            code, which = skim._judge_priorities(data, walked.copy(), 0, PRIORITIES_KIND, limits[VERSION],
                                                 limits[MAX_SAMPLE])
            return (SKIMMED if code == checks.OK else code), which
        if len(data) == end and fault != checks.NOT_CANONICAL:
            return (IN_PLACE if fault == checks.OK else fault), -1
    code, which, _ = skim.read_priorities(data, limits[MAX_BYTES], PRIORITIES_KIND, limits[VERSION], limits[MAX_SAMPLE])
    return (SKIMMED if code == checks.OK else code), which


@numba.njit(cache=True, nogil=True)
def _ints(data, at):  # pragma: no cover - compiled
    """(ok, worker, seq, version, and where each value starts): the three ints that end a canonical StepBatch at `at`,
    each in [0, 2**63), with nothing after them."""
    n, keys, ends = len(data), _INT_KEYS, _INT_KEY_ENDS
    values, starts = np.zeros(3, np.int64), np.zeros(3, np.int64)
    key = 0
    for k in range(3):
        for j in range(key, ends[k]):
            if at >= n or data[at] != keys[j]:
                return False, 0, 0, 0, 0, 0, 0
            at += 1
        key = ends[k]
        if at >= n:
            return False, 0, 0, 0, 0, 0, 0
        starts[k] = at
        tag = data[at]
        if tag < 0x80:
            values[k] = tag
            at += 1
            continue
        if tag < 0xCC or tag > 0xCF:
            return False, 0, 0, 0, 0, 0, 0
        size = 1 << (tag - 0xCC)
        if at + 1 + size > n:
            return False, 0, 0, 0, 0, 0, 0
        value = np.uint64(0)
        for b in range(size):
            value = (value << np.uint64(8)) | np.uint64(data[at + 1 + b])
        if value > _INT64_MAX:
            return False, 0, 0, 0, 0, 0, 0
        values[k] = np.int64(value)
        at += 1 + size
    return at == n, values[0], values[1], values[2], starts[0], starts[1], starts[2]
