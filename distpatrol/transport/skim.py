"""Compiled reading of a StepBatch or priority update in any key order: msgpack's grammar and limits, then our schema.

`read` (a StepBatch) and `read_priorities` walk the message once, from its bytes and without
building objects, and judge it as the msgpack path (`Codec._unpack_step_batch`,
`Codec._unpack_priorities`) would: the same first fault, in the same order, or where each array's
bytes lie. Whatever they do not model exactly (an ext, a duplicate key, a non-ASCII string, deeper
nesting than our messages have) they leave to msgpack: FALLBACK.
"""

from __future__ import annotations

import numba
import numpy as np

from distpatrol.transport import checks
from distpatrol.unowned import unowned as _unowned

#: Codes of `read`: its own, then checks' value codes (OK included) as they are.
FALLBACK, MALFORMED, VERSION, KIND, KEYS, INT_VALUE, DTYPE, SHAPE, BOOL_VALUE = range(100, 109)
#: Top-level keys of a StepBatch, then the state's and an array map's, in this order (`NAMES` rows).
TOP = ("v", "k", "worker", "seq", "version", "lakes", "first", "state", "actions", "rewards", "terminated", "valid")
STATE = ("idleness", "estimate", "positions", "active", "trail")
ARRAY = ("b", "d", "s")
#: Top-level keys of a priority update, and its arrays in the canonical layout's order (after v and k).
PRIORITY_TOP = ("v", "k", "index", "generation", "priorities")
PRIORITY_FIELDS = PRIORITY_TOP[2:]
#: The arrays by the index `read` names them with: the canonical layout's field order.
FIELDS = ("lakes", "first", "state.idleness", "state.estimate", "state.positions", "state.active", "state.trail",
          "actions", "rewards", "terminated", "valid")
#: Where each field's value is found: its key's row in NAMES; and the field of each key row (-1: not an array).
_FIELD_KEY = np.array([5, 6, 12, 13, 14, 15, 16, 8, 9, 10, 11], dtype=np.int64)
_FIELD_OF = np.full(len(TOP) + len(STATE) + len(ARRAY), -1, dtype=np.int64)
_FIELD_OF[_FIELD_KEY] = np.arange(len(_FIELD_KEY))
_V, _K, _WORKER, _SEQ, _VERSION, _STATE_KEY = 0, 1, 2, 3, 4, 7
_N_TOP, _N_STATE = len(TOP), len(STATE)
#: The first row of PRIORITY_TOP in the key table, and how many keys it has; then its arrays, by their rows in info.
_P_TOP, _N_P = _N_TOP + _N_STATE + len(ARRAY), len(PRIORITY_TOP)
_INDEX, _GENERATION, _PRIORITIES = range(3)
_P_FIELD_OF = np.array([-1, -1, _INDEX, _GENERATION, _PRIORITIES], dtype=np.int64)
#: The dtype strings of a priority update's arrays.
_I8_STR, _F8_STR = np.frombuffer(b"<i8", np.uint8), np.frombuffer(b"<f8", np.uint8)
_NO_DIMS = np.zeros(1, np.int64)
#: The order in which the msgpack path takes the arrays (state first, then lakes, actions, first, rewards, ...).
_TAKE_ORDER = np.array([2, 3, 4, 5, 6, 0, 7, 1, 8, 9, 10], dtype=np.int64)
_LAKES, _FIRST, _IDLENESS, _POSITIONS, _ACTIVE, _TRAIL, _ACTIONS, _REWARDS = 0, 1, 2, 4, 5, 6, 7, 8
#: msgpack-python's limits as the codec unpacks (codec._UNPACK_OPTIONS), and the deepest nesting modelled.
MAX_STR, MAX_ARRAY, MAX_MAP, MAX_DEPTH, MAX_DIMS = 64, 8, 16, 16, 8
#: Object kinds read by _head.
_BAD, _UINT, _NEG, _NIL, _BOOL, _FLOAT, _STR, _BIN, _LIST, _MAP, _EXT = range(11)
#: Columns of the per-field table: value kind; entries b, d, s found; unknown keys; b's kind, offset and length;
#: d's kind, offset and length; s's kind, length, a bit per entry that is an int; then up to MAX_DIMS dims.
(_F_KIND, _F_HAS_B, _F_HAS_D, _F_HAS_S, _F_OTHER, _B_KIND, _B_AT, _B_LEN, _D_KIND, _D_AT, _D_LEN,
 _S_KIND, _S_LEN, _S_INTS, _DIMS) = range(15)
_COLUMNS = _DIMS + MAX_DIMS
_INT64_MAX = np.uint64(2**63 - 1)


def _names_table() -> tuple[np.ndarray, np.ndarray]:
    """(rows of bytes, lengths) of the keys of TOP, STATE, ARRAY and PRIORITY_TOP, for the compiled key lookup."""
    keys = [name.encode() for name in (*TOP, *STATE, *ARRAY, *PRIORITY_TOP)]
    table = np.zeros((len(keys), max(map(len, keys))), dtype=np.uint8)
    for row, key in enumerate(keys):
        table[row, : len(key)] = np.frombuffer(key, dtype=np.uint8)
    return table, np.array([len(key) for key in keys], dtype=np.int64)


#: The key table (compiled in as constants): its rows of bytes, and their lengths.
_NAMES, _LENGTHS = _names_table()


@numba.njit(cache=True, nogil=True)
def _be(data, i, size):  # pragma: no cover - compiled
    """The big-endian unsigned int of `size` bytes at i."""
    value = np.uint64(0)
    for b in range(size):
        value = (value << np.uint64(8)) | np.uint64(data[i + b])
    return value


@numba.njit(cache=True, nogil=True)
def _head(data, i):  # pragma: no cover - compiled
    """(kind, value, next) of the msgpack object at i: an int's value (a negative one's magnitude), a string's,
    bin's or container's length; next is past the header (a string's or bin's bytes start there). _BAD past the
    end or at 0xc1."""
    n = len(data)
    if i >= n:
        return _BAD, np.uint64(0), i
    b = data[i]
    if b <= 0x7F:
        return _UINT, np.uint64(b), i + 1
    if b <= 0x8F:
        return _MAP, np.uint64(b & 0x0F), i + 1
    if b <= 0x9F:
        return _LIST, np.uint64(b & 0x0F), i + 1
    if b <= 0xBF:
        return _STR, np.uint64(b & 0x1F), i + 1
    if b >= 0xE0:
        return _NEG, np.uint64(256 - b), i + 1
    if b == 0xC0:
        return _NIL, np.uint64(0), i + 1
    if b == 0xC2 or b == 0xC3:
        return _BOOL, np.uint64(b - 0xC2), i + 1
    if b == 0xCA or b == 0xCB:
        size = 4 if b == 0xCA else 8
        return (_FLOAT, np.uint64(0), i + 1 + size) if i + 1 + size <= n else (_BAD, np.uint64(0), i)
    if 0xCC <= b <= 0xD3 or 0xC4 <= b <= 0xC6 or 0xD9 <= b <= 0xDF:
        if 0xCC <= b <= 0xD3:
            size = 1 << ((b - 0xCC) & 3)
        elif b <= 0xC6:
            size = 1 << (b - 0xC4)
        elif b <= 0xDB:
            size = 1 << (b - 0xD9)
        else:
            size = 2 if b in (0xDC, 0xDE) else 4
        if i + 1 + size > n:
            return _BAD, np.uint64(0), i
        value = _be(data, i + 1, size)
        if 0xD0 <= b <= 0xD3 and value >> np.uint64(8 * size - 1):  # a negative signed int: its magnitude
            magnitude = (~value + np.uint64(1)) & ((np.uint64(1) << np.uint64(8 * size)) - np.uint64(1)) if size < 8 else ~value + np.uint64(1)
            return _NEG, magnitude, i + 1 + size
        kind = _UINT if b >= 0xCC and b <= 0xD3 else (_BIN if b <= 0xC6 else (_STR if b <= 0xDB else (_LIST if b <= 0xDD else _MAP)))
        return kind, value, i + 1 + size
    return _EXT if b != 0xC1 else _BAD, np.uint64(0), i


@numba.njit(cache=True, nogil=True)
def _scalar(data, kind, value, at, max_bin):  # pragma: no cover - compiled
    """(code, next) after a non-container object read by _head: OK, MALFORMED (cut short, over a limit, 0xc1) or
    FALLBACK (an ext, a non-ASCII string)."""
    if kind == _BAD:
        return MALFORMED, at
    if kind == _EXT:
        return FALLBACK, at
    if kind == _STR or kind == _BIN:
        if value > np.uint64(MAX_STR if kind == _STR else max_bin):
            return MALFORMED, at
        end = at + np.int64(value)
        if end > len(data):
            return MALFORMED, at
        if kind == _STR:
            for j in range(at, end):
                if data[j] >= 0x80:
                    return FALLBACK, at
        return checks.OK, end
    return checks.OK, at


@numba.njit(cache=True, nogil=True)
def _skip(data, i, max_bin, stack):  # pragma: no cover - compiled
    """(code, next) past the whole object at i, checked as msgpack unpacks it (limits, map keys str or bin).

    `stack` is scratch room, (3, MAX_DEPTH) int64: each open container's entries, those left, whether a map.
    """
    kind, value, at = _head(data, i)
    if kind != _LIST and kind != _MAP:
        return _scalar(data, kind, value, at, max_bin)
    total, left, is_map = stack[0], stack[1], stack[2]
    depth = 0
    todo = 1
    while True:
        if todo == 0:
            if depth == 0:
                return checks.OK, i
            depth -= 1
            todo = left[depth]
            continue
        key = depth > 0 and is_map[depth - 1] == 1 and (total[depth - 1] - todo) % 2 == 0
        todo -= 1
        kind, value, at = _head(data, i)
        if key and kind != _STR and kind != _BIN and kind != _BAD and kind != _EXT:
            return MALFORMED, at  # strict_map_key
        if kind == _LIST or kind == _MAP:
            if value > np.uint64(MAX_ARRAY if kind == _LIST else MAX_MAP):
                return MALFORMED, at
            if depth == MAX_DEPTH:
                return FALLBACK, at
            left[depth] = todo
            depth += 1
            total[depth - 1] = np.int64(value) * (2 if kind == _MAP else 1)
            is_map[depth - 1] = 1 if kind == _MAP else 0
            todo = total[depth - 1]
            i = at
            continue
        code, i = _scalar(data, kind, value, at, max_bin)
        if code != checks.OK:
            return code, i


@numba.njit(cache=True, nogil=True)
def _key(data, at, length, lo, hi):  # pragma: no cover - compiled
    """The row in _NAMES[lo:hi] of the key data[at:at+length], or -1."""
    names, lengths = _NAMES, _LENGTHS
    for row in range(lo, hi):
        if lengths[row] == length:
            same = True
            for j in range(length):
                if data[at + j] != names[row, j]:
                    same = False
                    break
            if same:
                return row
    return -1


@numba.njit(cache=True, nogil=True)
def _map_key(data, at, max_bin, lo, hi):  # pragma: no cover - compiled
    """(code, row in _NAMES[lo:hi] or -1, next) of the map key at `at` (a str or bin, as strict_map_key wants)."""
    kind, length, start = _head(data, at)
    if kind != _STR and kind != _BIN:
        return (FALLBACK if kind == _EXT else MALFORMED), -1, start
    code, after = _scalar(data, kind, length, start, max_bin)
    if code != checks.OK or kind == _BIN:
        return code, -1, after
    return code, _key(data, start, np.int64(length), lo, hi), after


@numba.njit(cache=True, nogil=True)
def _array_map(data, at, max_bin, row, stack):  # pragma: no cover - compiled
    """(code, next) past the value at `at`, checked; where it is a map, its b, d and s go into `row`.

    A key found twice is FALLBACK (msgpack keeps the last; we do not model it).
    """
    kind, count, at_entries = _head(data, at)
    row[_F_KIND] = kind
    if kind != _MAP:
        return _skip(data, at, max_bin, stack)
    if count > np.uint64(MAX_MAP):
        return MALFORMED, at_entries
    at = at_entries
    base = _N_TOP + _N_STATE
    for _ in range(np.int64(count)):
        code, key, at = _map_key(data, at, max_bin, base, base + 3)
        if code != checks.OK:
            return code, at
        if key < 0:
            row[_F_OTHER] += 1
        elif row[_F_HAS_B + key - base]:
            return FALLBACK, at
        else:
            row[_F_HAS_B + key - base] = 1
            kind, length, start = _head(data, at)
            if key == base:
                row[_B_KIND], row[_B_AT], row[_B_LEN] = kind, start, np.int64(length)
            elif key == base + 1:
                row[_D_KIND], row[_D_AT], row[_D_LEN] = kind, start, np.int64(length)
            else:
                row[_S_KIND] = kind
                if kind == _LIST and length <= np.uint64(MAX_ARRAY):
                    row[_S_LEN] = np.int64(length)
                    at = start
                    for d in range(np.int64(length)):
                        kind, value, _ = _head(data, at)
                        if kind == _UINT or kind == _NEG:
                            row[_S_INTS] |= 1 << d
                            row[_DIMS + d] = np.int64(value) if kind == _UINT and value <= _INT64_MAX else -1
                        code, at = _skip(data, at, max_bin, stack)
                        if code != checks.OK:
                            return code, at
                    continue
        code, at = _skip(data, at, max_bin, stack)
        if code != checks.OK:
            return code, at
    return checks.OK, at


@numba.njit(cache=True, nogil=True)
def _value(data, at, max_bin, table, field, stack):  # pragma: no cover - compiled
    """(code, next) past a top-level value: an array map into table[field], or (field < 0) any object, skipped."""
    if field < 0:
        return _skip(data, at, max_bin, stack)
    return _array_map(data, at, max_bin, table[field], stack)


@numba.njit(cache=True, nogil=True)
def walk(data, max_bin):  # pragma: no cover - compiled
    """(code, unknown, info) of one pass over a StepBatch message: msgpack would unpack it (OK), MALFORMED, or FALLBACK.

    info holds where each top-level key's value starts (-1: absent; TOP order), then each state key's (STATE
    order), then a row of _COLUMNS per array map (FIELDS order); unknown is 1000 x the unknown top-level keys
    plus the state's. The keys are judged later, as the msgpack path does.
    """
    return _walk_map(data, max_bin, 0, _N_TOP, _FIELD_OF, _STATE_KEY, len(_FIELD_KEY))


@numba.njit(cache=True, nogil=True)
def _walk_map(message, max_bin, lo, n_top, field_of, state_key, n_fields):  # pragma: no cover - compiled
    """`walk` for a message whose top-level keys are the key table's rows lo..lo+n_top: field_of[k] is the array
    of top key k (-1: none), state_key the one holding the state map (-1: none), n_fields the arrays.

    The helpers get unowned views (`distpatrol.unowned`) of the message and of one scratch array: info, then
    the stack; info, a view of the scratch that every exit returns, keeps it alive.
    """
    size = n_top + _N_STATE + n_fields * _COLUMNS
    scratch = np.full(size + 3 * MAX_DEPTH, -1, np.int64)
    info = scratch[:size]
    data, room = _unowned(message), _unowned(scratch)
    top, state = room[:n_top], room[n_top : n_top + _N_STATE]
    table = room[n_top + _N_STATE : size].reshape((n_fields, _COLUMNS))
    table[:, 1:] = 0
    stack = room[size:].reshape((3, MAX_DEPTH))
    kind, count, at = _head(data, 0)
    if kind != _MAP or count > np.uint64(MAX_MAP):
        return MALFORMED, 0, info
    unknown = 0
    for _ in range(np.int64(count)):
        code, key, at = _map_key(data, at, max_bin, lo, lo + n_top)
        if code != checks.OK:
            return code, 0, info
        key -= lo if key >= 0 else 0
        if key >= 0 and top[key] >= 0:
            return FALLBACK, 0, info
        if key < 0:
            unknown += 1000
            code, at = _skip(data, at, max_bin, stack)
        elif key == state_key:
            top[key] = at
            code, at, found = _state_map(data, at, max_bin, state, table, stack)
            unknown += found
        else:
            top[key] = at
            code, at = _value(data, at, max_bin, table, field_of[key], stack)
        if code != checks.OK:
            return code, 0, info
    if at != len(data):
        return MALFORMED, 0, info  # msgpack: extra data
    return checks.OK, unknown, info


@numba.njit(cache=True, nogil=True)
def _state_map(data, at, max_bin, state, table, stack):  # pragma: no cover - compiled
    """(code, next, unknown keys) past the state's value at `at`; where it is a map, its arrays go into `table`."""
    kind, count, at_entries = _head(data, at)
    if kind != _MAP:
        code, after = _skip(data, at, max_bin, stack)
        return code, after, 0
    if count > np.uint64(MAX_MAP):
        return MALFORMED, at_entries, 0
    at, unknown = at_entries, 0
    for _ in range(np.int64(count)):
        code, key, at = _map_key(data, at, max_bin, _N_TOP, _N_TOP + _N_STATE)
        if code != checks.OK:
            return code, at, unknown
        if key < 0:
            unknown += 1
            code, at = _skip(data, at, max_bin, stack)
        elif state[key - _N_TOP] >= 0:
            return FALLBACK, at, unknown
        else:
            state[key - _N_TOP] = at
            code, at = _array_map(data, at, max_bin, table[_FIELD_OF[key]], stack)
        if code != checks.OK:
            return code, at, unknown
    return checks.OK, at, unknown


@numba.njit(cache=True, nogil=True)
def _is(data, at, length, expected):  # pragma: no cover - compiled
    """Whether data[at:at+length] is `expected`."""
    if length != len(expected):
        return False
    for j in range(length):
        if data[at + j] != expected[j]:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _array_fault(data, row, dtype, shape, ndim, itemsize, boolean, rows, max_rows):  # pragma: no cover - compiled
    """The fault of one array map as codec._array finds it (OK if none): a map of exactly b, d, s; dtype; shape;
    raw bytes; their length; bool bytes. rows -1: the leading dim is read, in 1..max_rows (codec._row_count)."""
    if row[_F_KIND] != _MAP:
        return MALFORMED
    if row[_F_OTHER] or not (row[_F_HAS_B] and row[_F_HAS_D] and row[_F_HAS_S]):
        return KEYS
    if row[_D_KIND] != _STR or not _is(data, row[_D_AT], row[_D_LEN], dtype):
        return DTYPE
    if row[_S_KIND] != _LIST or row[_S_LEN] != ndim or row[_S_INTS] != (1 << ndim) - 1:
        return SHAPE
    lead = row[_DIMS] if rows < 0 else rows
    if rows < 0 and not 1 <= lead <= max_rows:
        return SHAPE
    count = lead
    if row[_DIMS] != lead:
        return SHAPE
    for d in range(1, ndim):
        if row[_DIMS + d] != shape[d]:
            return SHAPE
        count *= shape[d]
    if row[_B_KIND] != _BIN:
        return MALFORMED
    if row[_B_LEN] != count * itemsize:
        return SHAPE
    if boolean:
        for j in range(row[_B_AT], row[_B_AT] + row[_B_LEN]):
            if data[j] > 1:
                return BOOL_VALUE
    return checks.OK


@numba.njit(cache=True, nogil=True)
def _values_fault(data, spans, taken, height, width, max_lakes):  # pragma: no cover - compiled
    """The first value fault (checks codes) of the cells, and of the lakes, actions and rewards when `taken`;
    spans[f] is (start, stop) of field f's bytes."""
    fault = checks._cells_fault_at(data, spans[_POSITIONS], spans[_TRAIL], height, width)
    if fault != checks.OK:
        return fault
    if taken[_LAKES] and not checks._distinct_below_at(data, spans[_LAKES], max_lakes):
        return checks.LAKES
    if taken[_ACTIONS] and not checks._actions_within_at(data, spans[_ACTIONS]):
        return checks.ACTIONS
    if taken[_REWARDS] and not checks._finite_f4_at(data, spans[_REWARDS]):
        return checks.REWARDS
    return checks.OK


@numba.njit(cache=True, nogil=True)
def _judge(message, walked, unknown, kind, dtypes, shapes, ndims, itemsizes, version, height, width,
          max_lakes):  # pragma: no cover - compiled
    """(code, which) of a walked StepBatch in the msgpack path's order: the version, kind, keys, the three ints
    (which: 0..2), the state map and its keys (which: -2), the row count and the state's arrays, then the other arrays (their
    values taken so far checked first at a fault there), then the values; which names the array (FIELDS), else -1.
    OK: every array is where info says, with `which` rows. The helpers get unowned views of the arguments."""
    data, info, kind = _unowned(message), _unowned(walked), _unowned(kind)
    dtypes, shapes, ndims = _unowned(dtypes), _unowned(shapes), _unowned(ndims)
    itemsizes = _unowned(itemsizes)
    top, state = info[:_N_TOP], info[_N_TOP : _N_TOP + _N_STATE]
    table = info[_N_TOP + _N_STATE :].reshape((len(_FIELD_KEY), _COLUMNS))
    at = top[_V]
    if at < 0:
        return VERSION, -1
    k, value, _ = _head(data, at)
    if k != _UINT or value != np.uint64(version):
        return VERSION, -1
    at = top[_K]
    if at < 0:
        return KIND, -1
    k, length, start = _head(data, at)
    if k != _STR or not _is(data, start, np.int64(length), kind):
        return KIND, -1
    if unknown >= 1000:
        return KEYS, -1
    for key in range(_N_TOP):
        if top[key] < 0:
            return KEYS, -1
    for i in range(3):
        k, value, _ = _head(data, top[_WORKER + i])
        if k != _UINT or value > _INT64_MAX:
            return INT_VALUE, i
    k, _, _ = _head(data, top[_STATE_KEY])
    if k != _MAP:
        return MALFORMED, -2
    if unknown % 1000:
        return KEYS, -2
    for key in range(_N_STATE):
        if state[key] < 0:
            return KEYS, -2
    row = table[_IDLENESS]
    rows = row[_DIMS]
    if not (row[_F_KIND] == _MAP and row[_F_HAS_S] and row[_S_KIND] == _LIST and row[_S_LEN] >= 1
            and row[_S_INTS] & 1 and 1 <= rows <= max_lakes):
        code = _array_fault(data, row, dtypes[_IDLENESS], shapes[_IDLENESS], ndims[_IDLENESS], itemsizes[_IDLENESS],
                            False, -1, max_lakes)
        return (code if code != checks.OK else SHAPE), _IDLENESS
    taken = np.zeros(len(_FIELD_KEY), np.bool_)
    spans = np.empty((len(_FIELD_KEY), 2), np.int64)
    spans[:, 0] = table[:, _B_AT]
    spans[:, 1] = table[:, _B_AT] + table[:, _B_LEN]
    for f in _TAKE_ORDER:
        boolean = f == _FIRST or f == _ACTIVE or f >= 9
        code = _array_fault(data, table[f], dtypes[f], shapes[f], ndims[f], itemsizes[f], boolean, rows, max_lakes)
        if code != checks.OK:
            if f < _IDLENESS or f > _TRAIL:  # past the state: what was taken is checked first
                fault = _values_fault(data, spans, taken, height, width, max_lakes)
                if fault != checks.OK:
                    return fault, -1
            return code, f
        taken[f] = True
    fault = _values_fault(data, spans, taken, height, width, max_lakes)
    return fault, (rows if fault == checks.OK else -1)


@numba.njit(cache=True, nogil=True)
def read(data, max_bin, kind, dtypes, shapes, ndims, itemsizes, version, height, width,
         max_lakes):  # pragma: no cover - compiled
    """(code, which, info) of a StepBatch message: walk's FALLBACK or MALFORMED, else _judge's code and which."""
    code, unknown, info = walk(data, max_bin)
    if code != checks.OK:
        return code, -1, info
    code, which = _judge(data, info, unknown, kind, dtypes, shapes, ndims, itemsizes, version, height, width, max_lakes)
    return code, which, info


@numba.njit(cache=True, nogil=True)
def ints(data, info):  # pragma: no cover - compiled
    """worker, seq and version of a judged StepBatch."""
    top = info[:_N_TOP]
    out = np.empty(3, np.int64)
    for i in range(3):
        _, value, _ = _head(data, top[_WORKER + i])
        out[i] = np.int64(value)
    return out


def array_at(info: np.ndarray, field: int) -> int:
    """Where the bytes of array `field` (FIELDS order) start in a judged message."""
    return int(info[_N_TOP + _N_STATE + field * _COLUMNS + _B_AT])


@numba.njit(cache=True, nogil=True)
def walk_priorities(data, max_bin):  # pragma: no cover - compiled
    """`walk` for a priority update: info holds where each PRIORITY_TOP key's value starts (-1: absent), room for
    a state it has none of, then a row of _COLUMNS per array map (PRIORITY_FIELDS order)."""
    return _walk_map(data, max_bin, _P_TOP, _N_P, _P_FIELD_OF, -1, 3)


@numba.njit(cache=True, nogil=True)
def _judge_priorities(message, walked, unknown, kind, version, max_rows):  # pragma: no cover - compiled
    """(code, which) of a walked priority update in the msgpack path's order: the version, kind and keys, the
    index's row count, then each array (which: PRIORITY_FIELDS) and its values (checks' INDEX, NON_FINITE,
    NEGATIVE, GENERATION) in the order index, priorities, generation. OK: which is the row count. The helpers
    get unowned views of the arguments."""
    data, info, kind = _unowned(message), _unowned(walked), _unowned(kind)
    top, table = info[:_N_P], info[_N_P + _N_STATE :].reshape((3, _COLUMNS))
    k, value, _ = _head(data, top[0]) if top[0] >= 0 else (_BAD, np.uint64(0), 0)
    if k != _UINT or value != np.uint64(version):
        return VERSION, -1
    k, length, start = _head(data, top[1]) if top[1] >= 0 else (_BAD, np.uint64(0), 0)
    if k != _STR or not _is(data, start, np.int64(length), kind):
        return KIND, -1
    if unknown:
        return KEYS, -1
    for key in range(_N_P):
        if top[key] < 0:
            return KEYS, -1
    row = table[_INDEX]
    rows = row[_DIMS]
    if not (row[_F_KIND] == _MAP and row[_F_HAS_S] and row[_S_KIND] == _LIST and row[_S_LEN] >= 1
            and row[_S_INTS] & 1 and 1 <= rows <= max_rows):
        code = _array_fault(data, row, _I8_STR, _NO_DIMS, 1, 8, False, -1, max_rows)
        return (code if code != checks.OK else SHAPE), _INDEX
    for field in (_INDEX, _PRIORITIES, _GENERATION):
        code = _array_fault(data, table[field], _F8_STR if field == _PRIORITIES else _I8_STR, _NO_DIMS, 1, 8, False,
                            rows, max_rows)
        if code != checks.OK:
            return code, field
        span = np.array([table[field, _B_AT], table[field, _B_AT] + table[field, _B_LEN]])
        if field == _PRIORITIES:
            fault = checks._priorities_fault_at(data, span)
            if fault != checks.OK:
                return fault, field
        elif not checks._nonnegative_i8_at(data, span):
            return (checks.INDEX if field == _INDEX else checks.GENERATION), field
    return checks.OK, rows


@numba.njit(cache=True, nogil=True)
def read_priorities(data, max_bin, kind, version, max_rows):  # pragma: no cover - compiled
    """(code, which, info) of a priority update: walk_priorities' FALLBACK or MALFORMED, else _judge_priorities'."""
    code, unknown, info = walk_priorities(data, max_bin)
    if code != checks.OK:
        return code, -1, info
    code, which = _judge_priorities(data, info, unknown, kind, version, max_rows)
    return code, which, info


def priorities_array_at(info: np.ndarray, field: int) -> int:
    """Where the bytes of array `field` (PRIORITY_FIELDS order) start in a judged priority update."""
    return int(info[_N_P + _N_STATE + field * _COLUMNS + _B_AT])
