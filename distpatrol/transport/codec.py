"""The wire format: strict, versioned msgpack messages whose arrays travel as raw bytes, checked before use."""

from __future__ import annotations

import hashlib
import math
import threading
from dataclasses import dataclass, field

import msgpack
import numpy as np

from distpatrol.transport.keys import NETS
from distpatrol.types import Sample, SampleInfo, StepBatch, StepState, WeightsMsg

SCHEMA_VERSION = 1
"""Bumped on every change of a message's layout; receivers drop other versions."""

REASONS = ("oversized", "malformed", "version", "kind", "keys", "dtype", "shape", "value", "non_finite", "checksum")
"""Why a message is rejected (DecodeError.reason)."""

_INT64_MAX = 2**63 - 1
#: Room for the fields around a weights blob (net, version, checksum, msgpack headers).
_WEIGHTS_HEADER = 4096
#: Wire dtypes (explicit byte order, so the format does not depend on the host).
_U8, _I8, _I16, _I64 = np.dtype("|u1"), np.dtype("|i1"), np.dtype("<i2"), np.dtype("<i8")
_F32, _F64, _BOOL = np.dtype("<f4"), np.dtype("<f8"), np.dtype("|b1")

_ARRAY_KEYS = frozenset({"b", "d", "s"})
_STATE_KEYS = frozenset({"idleness", "estimate", "positions", "active", "trail"})
_STEP_KEYS = frozenset(
    {"v", "k", "worker", "seq", "version", "lakes", "first", "state", "actions", "rewards", "terminated", "valid"}
)
_REQUEST_KEYS = frozenset({"v", "k", "id", "batch_size", "beta"})
_SAMPLE_KEYS = frozenset({"v", "k", "id", "sample"})
_SAMPLE_BODY_KEYS = frozenset(
    {"index", "generation", "weight", "state", "next_state", "agent", "action", "reward", "discount", "version"}
)
_PRIORITY_KEYS = frozenset({"v", "k", "index", "generation", "priorities"})
_WEIGHTS_KEYS = frozenset({"v", "k", "net", "version", "sha256", "blob"})


class DecodeError(ValueError):
    """A message that must be dropped; `reason` is one of REASONS."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Limits:
    """What a receiver accepts: the state shapes of the run and upper bounds on sizes."""

    n_agents: int
    height: int
    width: int
    trail_length: int
    max_lakes: int = 4096
    """Lakes per StepBatch; lake indices must lie in [0, max_lakes)."""
    max_sample: int = 4096
    """Transitions per sample, sample request and priority update."""
    max_message_bytes: int = 64 * 2**20
    """Larger messages (other than weights) are dropped unread."""
    max_weights_bytes: int = 1 << 30
    """Largest weights blob."""

    def __post_init__(self):
        for name in ("n_agents", "height", "width", "trail_length", "max_lakes", "max_sample",
                     "max_message_bytes", "max_weights_bytes"):
            value = getattr(self, name)
            if type(value) is not int or value < 1:
                raise ValueError(f"Limits.{name}: expected an int >= 1, got {value!r}")
        if max(self.height, self.width) > np.iinfo(np.int16).max:
            raise ValueError("Limits: the map must fit int16 cells")


@dataclass(frozen=True)
class SampleRequest:
    """A learner's request for `batch_size` transitions with IS exponent `beta`."""

    batch_size: int
    beta: float
    request_id: int


@dataclass(frozen=True, eq=False)
class Priorities:
    """New priorities of sampled slots, with the generations they were sampled at."""

    index: np.ndarray
    """(S,) int64."""
    generation: np.ndarray
    """(S,) int64."""
    priorities: np.ndarray
    """(S,) float64, finite and >= 0."""


@dataclass
class DropCounts:
    """Rejected messages by reason, for receivers' stats and metrics (thread-safe)."""

    counts: dict[str, int] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def add(self, reason: str) -> None:
        """Count one message dropped for `reason`."""
        with self._lock:
            self.counts[reason] = self.counts.get(reason, 0) + 1

    @property
    def total(self) -> int:
        """Messages dropped, all reasons."""
        with self._lock:
            return sum(self.counts.values())


class Codec:
    """Encodes the five messages and decodes them strictly against `Limits`.

    Every message is a msgpack map `{"v": SCHEMA_VERSION, "k": kind, ...}` with exactly its keys;
    an array is `{"b": raw bytes, "d": numpy dtype string, "s": shape}`. Encoders convert to the
    wire dtypes (refusing integer values that do not fit); decoders check sizes, keys, dtypes,
    shapes and values before building anything, raise DecodeError otherwise, and return read-only
    arrays backed by bytes objects of their own (never the input buffer).

    Examples:
        >>> codec = Codec(Limits(n_agents=2, height=5, width=5, trail_length=3))
        >>> codec.decode_sample_request(codec.encode_sample_request(64, 0.4, request_id=7))
        SampleRequest(batch_size=64, beta=0.4, request_id=7)
        >>> try:
        ...     codec.decode_step_batch(b"junk")
        ... except DecodeError as error:
        ...     print(error.reason)
        malformed
    """

    def __init__(self, limits: Limits):
        self.limits = limits
        n, t = limits.n_agents, limits.trail_length
        self._state_tail = {
            "idleness": (_U8, (limits.height, limits.width)),
            "estimate": (_U8, (limits.height, limits.width)),
            "positions": (_I16, (n, 2)),
            "active": (_BOOL, (n,)),
            "trail": (_I16, (n, t, 2)),
        }

    # ------------------------------------------------------------------ step batches
    def encode_step_batch(self, batch: StepBatch) -> bytes:
        """A worker's StepBatch."""
        return _pack(
            "step_batch", worker=int(batch.worker), seq=int(batch.seq), version=int(batch.version),
            lakes=_wire("lakes", batch.lakes, _I64), first=_wire("first", batch.first, _BOOL),
            state=self._encode_state(batch.state), actions=_wire("actions", batch.actions, _I8),
            rewards=_wire("rewards", batch.rewards, _F32), terminated=_wire("terminated", batch.terminated, _BOOL),
            valid=_wire("valid", batch.valid, _BOOL),
        )

    def decode_step_batch(self, data: bytes) -> StepBatch:
        """A StepBatch of 1..max_lakes distinct lakes in [0, max_lakes), or DecodeError."""
        lim = self.limits
        msg = _unpack(data, "step_batch", _STEP_KEYS, lim.max_message_bytes)
        worker, seq, version = (_int(msg, name) for name in ("worker", "seq", "version"))
        state = self._decode_state(msg["state"], "state", max_rows=lim.max_lakes)
        rows, n = len(state.active), lim.n_agents
        lakes = _array(msg["lakes"], "lakes", _I64, (rows,))
        if lakes.min() < 0 or lakes.max() >= lim.max_lakes or len(np.unique(lakes)) != rows:
            raise DecodeError("value", f"lakes: expected distinct indices in [0, {lim.max_lakes})")
        actions = _array(msg["actions"], "actions", _I8, (rows, n))
        if actions.min() < -1 or actions.max() > 7:
            raise DecodeError("value", "actions: expected values in [-1, 7]")
        return StepBatch(
            worker=worker, seq=seq, version=version, lakes=lakes, first=_array(msg["first"], "first", _BOOL, (rows,)),
            state=state, actions=actions, rewards=_finite(_array(msg["rewards"], "rewards", _F32, (rows, n)), "rewards"),
            terminated=_array(msg["terminated"], "terminated", _BOOL, (rows, n)),
            valid=_array(msg["valid"], "valid", _BOOL, (rows, n)),
        )

    # ------------------------------------------------------------------ sample requests and samples
    def encode_sample_request(self, batch_size: int, beta: float, request_id: int) -> bytes:
        """A learner's request for a batch."""
        return _pack("sample_request", id=int(request_id), batch_size=int(batch_size), beta=float(beta))

    def decode_sample_request(self, data: bytes) -> SampleRequest:
        """batch_size in 1..max_sample, beta in [0, 1], request_id >= 0, or DecodeError."""
        msg = _unpack(data, "sample_request", _REQUEST_KEYS, self.limits.max_message_bytes)
        beta = msg["beta"]
        if type(beta) is not float or not 0.0 <= beta <= 1.0:
            raise DecodeError("value", f"beta: expected a float in [0, 1], got {beta!r}")
        batch_size = _int(msg, "batch_size", low=1, high=self.limits.max_sample)
        return SampleRequest(batch_size=batch_size, beta=beta, request_id=_int(msg, "id"))

    def encode_sample(self, sample: Sample | None, request_id: int) -> bytes:
        """The reply to request `request_id`: a batch, or None for "not ready yet"."""
        body = None
        if sample is not None:
            info = sample.info
            body = {
                "index": _wire("index", info.index, _I64), "generation": _wire("generation", info.generation, _I64),
                "weight": _wire("weight", info.weight, _F32), "state": self._encode_state(sample.state),
                "next_state": self._encode_state(sample.next_state), "agent": _wire("agent", sample.agent, _I64),
                "action": _wire("action", sample.action, _I64), "reward": _wire("reward", sample.reward, _F32),
                "discount": _wire("discount", sample.discount, _F32), "version": _wire("version", sample.version, _I64),
            }
        return _pack("sample", id=int(request_id), sample=body)

    def decode_sample(self, data: bytes) -> tuple[int, Sample | None]:
        """(request_id, the batch or None), or DecodeError."""
        lim = self.limits
        msg = _unpack(data, "sample", _SAMPLE_KEYS, lim.max_message_bytes)
        request_id, body = _int(msg, "id"), msg["sample"]
        if body is None:
            return request_id, None
        _keys(body, _SAMPLE_BODY_KEYS, "sample")
        index = _nonnegative(_array(body["index"], "index", _I64, (None,), lim.max_sample), "index")
        rows = (len(index),)
        agent = _array(body["agent"], "agent", _I64, rows)
        action = _array(body["action"], "action", _I64, rows)
        if agent.min() < 0 or agent.max() >= lim.n_agents:
            raise DecodeError("value", f"agent: expected values in [0, {lim.n_agents})")
        if action.min() < 0 or action.max() > 7:
            raise DecodeError("value", "action: expected values in [0, 8)")
        info = SampleInfo(
            index=index, generation=_nonnegative(_array(body["generation"], "generation", _I64, rows), "generation"),
            weight=_finite(_array(body["weight"], "weight", _F32, rows), "weight"),
        )
        sample = Sample(
            info=info, state=self._decode_state(body["state"], "state", rows=rows[0]),
            next_state=self._decode_state(body["next_state"], "next_state", rows=rows[0]), agent=agent, action=action,
            reward=_finite(_array(body["reward"], "reward", _F32, rows), "reward"),
            discount=_finite(_array(body["discount"], "discount", _F32, rows), "discount"),
            version=_nonnegative(_array(body["version"], "version", _I64, rows), "version"),
        )
        return request_id, sample

    # ------------------------------------------------------------------ priorities
    def encode_priorities(self, index: np.ndarray, generation: np.ndarray, priorities: np.ndarray) -> bytes:
        """New priorities of the slots `index` sampled at `generation`."""
        return _pack(
            "priorities", index=_wire("index", index, _I64), generation=_wire("generation", generation, _I64),
            priorities=_wire("priorities", priorities, _F64),
        )

    def decode_priorities(self, data: bytes) -> Priorities:
        """1..max_sample slots with finite priorities >= 0, or DecodeError."""
        msg = _unpack(data, "priorities", _PRIORITY_KEYS, self.limits.max_message_bytes)
        index = _nonnegative(_array(msg["index"], "index", _I64, (None,), self.limits.max_sample), "index")
        rows = (len(index),)
        priorities = _finite(_array(msg["priorities"], "priorities", _F64, rows), "priorities")
        if priorities.min() < 0:
            raise DecodeError("value", "priorities: expected values >= 0")
        generation = _nonnegative(_array(msg["generation"], "generation", _I64, rows), "generation")
        return Priorities(index=index, generation=generation, priorities=priorities)

    # ------------------------------------------------------------------ weights
    def encode_weights(self, msg: WeightsMsg, net: str) -> bytes:
        """Versioned weights of `net` ("qnet" or "vae") with the sha256 of the blob."""
        blob = bytes(msg.blob)
        return _pack("weights", net=net, version=int(msg.version), sha256=hashlib.sha256(blob).digest(), blob=blob)

    def decode_weights(self, data: bytes) -> tuple[str, WeightsMsg]:
        """(net, weights) whose blob matches its checksum, or DecodeError."""
        cap = self.limits.max_weights_bytes
        msg = _unpack(data, "weights", _WEIGHTS_KEYS, cap + _WEIGHTS_HEADER)
        net, blob, digest = msg["net"], msg["blob"], msg["sha256"]
        if net not in NETS:
            raise DecodeError("value", f"net: expected one of {NETS}, got {net!r}")
        if type(blob) is not bytes or type(digest) is not bytes or len(digest) != 32:
            raise DecodeError("malformed", "blob and sha256 must be bytes (sha256: 32 of them)")
        if len(blob) > cap:
            raise DecodeError("oversized", f"blob of {len(blob)} bytes > {cap}")
        version = _int(msg, "version")
        if hashlib.sha256(blob).digest() != digest:
            raise DecodeError("checksum", "the blob does not match its sha256")
        return net, WeightsMsg(version=version, blob=blob)

    # ------------------------------------------------------------------ states
    def _encode_state(self, state: StepState) -> dict:
        return {name: _wire(name, getattr(state, name), dtype) for name, (dtype, _) in self._state_tail.items()}

    def _decode_state(self, value, name: str, *, rows: int | None = None, max_rows: int = 0) -> StepState:
        """A StepState of `rows` rows (or of 1..max_rows, read from its idleness) with cells on the map."""
        _keys(value, _STATE_KEYS, name)
        tail = self._state_tail
        idleness = _array(value["idleness"], f"{name}.idleness", _U8, (rows, *tail["idleness"][1]), max_rows)
        rows = len(idleness)
        arrays = {
            field_name: _array(value[field_name], f"{name}.{field_name}", dtype, (rows, *shape))
            for field_name, (dtype, shape) in tail.items() if field_name != "idleness"
        }
        height, width = self.limits.height, self.limits.width
        for field_name, none_allowed in (("positions", False), ("trail", True)):
            cells = arrays[field_name]
            r, c = cells[..., 0], cells[..., 1]
            ok = (r >= 0) & (r < height) & (c >= 0) & (c < width)
            if none_allowed:
                ok |= (r == -1) & (c == -1)
            if not ok.all():
                raise DecodeError("value", f"{name}.{field_name}: cells off the {height}x{width} map")
        return StepState(idleness=idleness, **arrays)


def _pack(kind: str, **fields) -> bytes:
    return msgpack.packb({"v": SCHEMA_VERSION, "k": kind, **fields}, use_bin_type=True)


def _wire(name: str, values, dtype: np.dtype) -> dict:
    """The array map of `values` in the wire dtype; ValueError when integer or bool values do not fit it."""
    array = np.asarray(values)
    if array.dtype != dtype:
        cast = array.astype(dtype)
        if dtype.kind != "f" and not np.array_equal(cast, array):
            raise ValueError(f"{name}: values do not fit {dtype}")
        array = cast
    return {"b": array.tobytes(), "d": dtype.str, "s": list(array.shape)}


def _unpack(data: bytes, kind: str, keys: frozenset, max_bytes: int) -> dict:
    """The top-level map of a `kind` message with exactly `keys`, after the size, version and kind checks."""
    if len(data) > max_bytes:
        raise DecodeError("oversized", f"{len(data)} bytes > {max_bytes}")
    try:
        msg = msgpack.unpackb(
            data, raw=False, strict_map_key=True, max_bin_len=max_bytes, max_str_len=64, max_array_len=8,
            max_map_len=16, max_ext_len=0,
        )
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise DecodeError("malformed", f"{type(exc).__name__}: {exc}") from exc
    if not isinstance(msg, dict):
        raise DecodeError("malformed", f"expected a map, got {type(msg).__name__}")
    version = msg.get("v")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise DecodeError("version", f"schema version {version!r}, expected {SCHEMA_VERSION}")
    if msg.get("k") != kind:
        raise DecodeError("kind", f"message kind {msg.get('k')!r}, expected {kind!r}")
    _keys(msg, keys, kind)
    return msg


def _keys(value, keys: frozenset, name: str) -> None:
    """`value` must be a map with exactly `keys`."""
    if not isinstance(value, dict):
        raise DecodeError("malformed", f"{name}: expected a map, got {type(value).__name__}")
    if value.keys() != keys:
        missing = sorted(keys - value.keys())
        extra = sorted(map(repr, value.keys() - keys))
        raise DecodeError("keys", f"{name}: missing {missing}, unexpected {extra}")


def _int(msg: dict, name: str, low: int = 0, high: int = _INT64_MAX) -> int:
    value = msg[name]
    if type(value) is not int or not low <= value <= high:
        raise DecodeError("value", f"{name}: expected an int in [{low}, {high}], got {value!r}")
    return value


def _array(value, name: str, dtype: np.dtype, shape: tuple, max_rows: int = 0) -> np.ndarray:
    """A read-only array from its map: exact dtype, `shape` (a leading None: 1..max_rows rows), whole bytes.

    Bool arrays must hold only 0 and 1 bytes.
    """
    _keys(value, _ARRAY_KEYS, name)
    data, dtype_str, dims = value["b"], value["d"], value["s"]
    if dtype_str != dtype.str:
        raise DecodeError("dtype", f"{name}: dtype {dtype_str!r}, expected {dtype.str!r}")
    if type(dims) is not list or len(dims) != len(shape) or any(type(d) is not int for d in dims):
        raise DecodeError("shape", f"{name}: shape {dims!r}, expected {len(shape)} ints")
    if shape[0] is None:
        if not 1 <= dims[0] <= max_rows:
            raise DecodeError("shape", f"{name}: {dims[0]} rows, expected 1..{max_rows}")
        shape = (dims[0], *shape[1:])
    if tuple(dims) != shape:
        raise DecodeError("shape", f"{name}: shape {dims}, expected {list(shape)}")
    if type(data) is not bytes:
        raise DecodeError("malformed", f"{name}: expected raw bytes")
    if len(data) != math.prod(shape) * dtype.itemsize:
        raise DecodeError("shape", f"{name}: {len(data)} bytes for shape {list(shape)} of {dtype.str}")
    if dtype == _BOOL and data.translate(None, b"\x00\x01"):
        raise DecodeError("value", f"{name}: bool bytes other than 0 and 1")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _finite(array: np.ndarray, name: str) -> np.ndarray:
    if not np.isfinite(array).all():
        raise DecodeError("non_finite", f"{name}: NaN or infinite values")
    return array


def _nonnegative(array: np.ndarray, name: str) -> np.ndarray:
    if array.min() < 0:
        raise DecodeError("value", f"{name}: expected values >= 0")
    return array
