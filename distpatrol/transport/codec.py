"""The wire format: StepBatches and priority updates as fixed binary frames, the other messages as strict msgpack."""

from __future__ import annotations

import hashlib
import math
import struct
import threading
from collections import Counter
from dataclasses import dataclass
from typing import NamedTuple

import msgpack
import numpy as np

from distpatrol.transport.keys import NETS
from distpatrol.types import ReplayStatus, Sample, SampleInfo, StepBatch, StepState, WeightsMsg

SCHEMA_VERSION = 3
"""Bumped on every change of a message's layout; receivers drop other versions."""

REASONS = ("oversized", "malformed", "version", "kind", "keys", "dtype", "shape", "value", "non_finite", "checksum")
"""Why a message is rejected (DecodeError.reason)."""

MAGIC = b"DPFR"
"""The first bytes of every frame."""
STEP_BATCH, PRIORITIES = 1, 2
"""The kinds of frame."""


class StepHeader(NamedTuple):
    """The header of a StepBatch frame (STEP_HEADER); its rows and map fix where each array lies."""

    magic: bytes
    kind: int
    schema: int
    worker: int
    seq: int
    version: int
    rows: int
    n_agents: int
    height: int
    width: int
    trail_length: int


class PriorityHeader(NamedTuple):
    """The header of a priority-update frame (PRIORITY_HEADER)."""

    magic: bytes
    kind: int
    schema: int
    rows: int


#: The headers, little-endian, 8-byte multiples (the arrays after them sit aligned); both start as _PREFIX.
STEP_HEADER = struct.Struct("<4sHHqqqqHHHH")
PRIORITY_HEADER = struct.Struct("<4sHHq")
_PREFIX = struct.Struct("<4sHH")

_INT64_MAX = 2**63 - 1
#: Room for the fields around a weights blob (net, version, checksum, msgpack headers).
_WEIGHTS_HEADER = 4096
#: Wire dtypes (explicit byte order, so the format does not depend on the host).
_U8, _I8, _I16, _I64 = np.dtype("|u1"), np.dtype("|i1"), np.dtype("<i2"), np.dtype("<i8")
_F32, _F64, _BOOL = np.dtype("<f4"), np.dtype("<f8"), np.dtype("|b1")

_ARRAY_KEYS = frozenset({"b", "d", "s"})
_STATE_KEYS = frozenset({"idleness", "estimate", "positions", "active", "trail"})
_REQUEST_KEYS = frozenset({"v", "k", "id", "batch_size", "beta"})
_SAMPLE_KEYS = frozenset({"v", "k", "id", "sample"})
_SAMPLE_BODY_KEYS = frozenset(
    {"index", "generation", "weight", "q", "state", "next_state", "agent", "action", "reward", "discount", "version"}
)
_STATUS_KEYS = frozenset({"v", "k", "id", "mass", "min_q", "size", "ready"})
_WEIGHTS_KEYS = frozenset({"v", "k", "net", "version", "sha256", "blob"})
_CREDIT_KEYS = frozenset({"v", "k", "share", "next_seq"})
_VAE_EXAMPLE_KEYS = frozenset({"v", "k", "worker", "visited", "samples", "truth"})


class DecodeError(ValueError):
    """A message that must be dropped: `reason` (one of REASONS) in a word, `detail` for people."""

    def __init__(self, reason: str, detail: str):
        super().__init__(reason, detail)
        self.reason, self.detail = reason, detail

    def __str__(self) -> str:
        return f"{self.reason}: {self.detail}"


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
    max_workers: int = 4096
    """Workers a credits message may name."""

    def __post_init__(self):
        for name in ("n_agents", "height", "width", "trail_length", "max_lakes", "max_sample",
                     "max_message_bytes", "max_weights_bytes", "max_workers"):
            value = getattr(self, name)
            if type(value) is not int or value < 1:
                raise ValueError(f"Limits.{name}: expected an int >= 1, got {value!r}")
        if max(self.height, self.width) > np.iinfo(np.int16).max:
            raise ValueError("Limits: the map must fit int16 cells")
        if max(self.n_agents, self.trail_length) > np.iinfo(np.uint16).max:
            raise ValueError("Limits: n_agents and trail_length must fit a frame header's uint16")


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


@dataclass(frozen=True, eq=False)
class Credits:
    """The replay service's insert credits: how far each worker may run ahead of what replay has taken in."""

    share: int
    """Agent-transitions each worker may have in flight (sent, not yet ingested) now."""
    next_seq: np.ndarray
    """(W,) int64: per worker, the sequence number after the last message ingested (0: none yet)."""


@dataclass(frozen=True, eq=False)
class VAEExamples:
    """A worker's (partial observation, ground truth) pairs for online VAE training, one row per lake."""

    worker: int
    visited: np.ndarray
    """(R, H, W) bool: the visit mask M^t."""
    samples: np.ndarray
    """(R, H, W) float32 in [0, 1]: the sample map Y^t."""
    truth: np.ndarray
    """(R, H, W) float32 in [0, 1]: the ground truth."""


class DropCounts:
    """Rejected messages by reason, for receivers' stats and metrics (thread-safe)."""

    def __init__(self):
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def add(self, reason: str) -> None:
        """Count one message dropped for `reason`."""
        with self._lock:
            self._counts[reason] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Messages dropped by reason (a new dict)."""
        with self._lock:
            return dict(self._counts)

    @property
    def total(self) -> int:
        """Messages dropped, all reasons."""
        return sum(self.counts.values())

    def __repr__(self) -> str:
        return f"DropCounts({self.counts})"


class Codec:
    """Encodes the eight messages and decodes them strictly against `Limits`.

    A StepBatch or a priority update is a frame: a fixed header (`StepHeader`, `PriorityHeader`)
    then its arrays back to back in the order of `_step_fields` (widest items first, so each one
    sits aligned), their offsets fixed by the header's row count. Decoding reads the header,
    checks the exact length, takes read-only views of the received bytes and checks the values
    with numpy. Every other message is a msgpack map `{"v": SCHEMA_VERSION, "k": kind, ...}` with
    exactly its keys, its arrays `{"b": raw bytes, "d": dtype string, "s": shape}`. Encoders
    convert to the wire dtypes (refusing values that do not fit); decoders raise DecodeError for
    anything else and return read-only arrays that never alias a mutable input buffer.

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

    # ------------------------------------------------------------------ step batches
    def encode_step_batch(self, batch: StepBatch) -> bytes:
        """A worker's StepBatch as a frame; ValueError where an array does not fit this run's shapes."""
        lim, state, rows = self.limits, batch.state, len(batch.lakes)
        arrays = {
            "lakes": batch.lakes, "rewards": batch.rewards, "positions": state.positions, "trail": state.trail,
            "idleness": state.idleness, "estimate": state.estimate, "actions": batch.actions, "first": batch.first,
            "active": state.active, "terminated": batch.terminated, "valid": batch.valid,
        }
        header = (MAGIC, STEP_BATCH, SCHEMA_VERSION, int(batch.worker), int(batch.seq), int(batch.version), rows,
                  lim.n_agents, lim.height, lim.width, lim.trail_length)
        return _frame(STEP_HEADER, header, arrays, self._step_fields(rows))

    def decode_step_batch(self, data: bytes) -> StepBatch:
        """A StepBatch of 1..max_lakes distinct lakes in [0, max_lakes) on this run's map, or DecodeError."""
        lim = self.limits
        data, head = _header(data, STEP_HEADER, STEP_BATCH, lim.max_message_bytes)
        head = StepHeader._make(head)
        if (head.n_agents, head.height, head.width, head.trail_length) != (
            lim.n_agents, lim.height, lim.width, lim.trail_length
        ):
            raise DecodeError("shape", f"{head.n_agents} agents on a {head.height}x{head.width} map with trails of "
                                       f"{head.trail_length}: not this run's")
        a = _views(data, STEP_HEADER.size, self._step_fields(_rows(head.rows, lim.max_lakes)))
        if min(head.worker, head.seq, head.version) < 0:
            raise DecodeError("value", "worker, seq and version: expected ints >= 0")
        self._check_step_values(a)
        state = StepState(a["idleness"], a["estimate"], a["positions"], a["active"], a["trail"])
        return StepBatch(
            worker=head.worker, seq=head.seq, version=head.version, lakes=a["lakes"], first=a["first"], state=state,
            actions=a["actions"], rewards=a["rewards"], terminated=a["terminated"], valid=a["valid"],
        )

    def _step_fields(self, rows: int) -> tuple:
        """(name, dtype, shape) of a StepBatch frame's arrays of `rows` lakes, in frame order (widest items first)."""
        lim = self.limits
        n, map_shape, per_agent = lim.n_agents, (rows, lim.height, lim.width), (rows, lim.n_agents)
        return (
            ("lakes", _I64, (rows,)), ("rewards", _F32, per_agent), ("positions", _I16, (rows, n, 2)),
            ("trail", _I16, (rows, n, lim.trail_length, 2)), ("idleness", _U8, map_shape),
            ("estimate", _U8, map_shape), ("actions", _I8, per_agent), ("first", _BOOL, (rows,)),
            ("active", _BOOL, per_agent), ("terminated", _BOOL, per_agent), ("valid", _BOOL, per_agent),
        )

    def _check_step_values(self, arrays: dict[str, np.ndarray]) -> None:
        """Bools 0 or 1, cells on the map, lakes distinct in [0, max_lakes), actions in [-1, 7], finite rewards."""
        for name in ("first", "active", "terminated", "valid"):
            _check_bools(arrays[name], name)
        self._check_cells(arrays["positions"], arrays["trail"], "state")
        lakes = np.sort(arrays["lakes"])
        if lakes[0] < 0 or lakes[-1] >= self.limits.max_lakes or (lakes[1:] == lakes[:-1]).any():
            raise DecodeError("value", f"lakes: expected distinct indices in [0, {self.limits.max_lakes})")
        if arrays["actions"].tobytes().translate(None, _ACTION_BYTES):
            raise DecodeError("value", "actions: expected values in [-1, 7]")
        _check_finite(arrays["rewards"], "rewards")

    def _check_cells(self, positions: np.ndarray, trail: np.ndarray, name: str) -> None:
        """Positions on the map; trail entries on it or (-1, -1) (no waypoint yet)."""
        height, width = self.limits.height, self.limits.width
        if not _on_map(positions, height, width):
            raise DecodeError("value", f"{name}.positions: cells off the {height}x{width} map")
        pairs = trail.view(np.uint32)  # a (row, col) int16 pair as one number: (-1, -1) is 0xFFFFFFFF
        if not _on_map(pairs[pairs != 0xFFFFFFFF], height, width):
            raise DecodeError("value", f"{name}.trail: cells off the {height}x{width} map")

    # ------------------------------------------------------------------ priorities
    def encode_priorities(self, index: np.ndarray, generation: np.ndarray, priorities: np.ndarray) -> bytes:
        """New priorities of the slots `index` sampled at `generation`, as a frame (ValueError for unequal lengths)."""
        rows = len(index)
        arrays = {"index": index, "generation": generation, "priorities": priorities}
        return _frame(PRIORITY_HEADER, (MAGIC, PRIORITIES, SCHEMA_VERSION, rows), arrays, _priority_fields(rows))

    def decode_priorities(self, data: bytes) -> Priorities:
        """1..max_sample slots and generations >= 0 with finite priorities >= 0, or DecodeError."""
        data, head = _header(data, PRIORITY_HEADER, PRIORITIES, self.limits.max_message_bytes)
        rows = _rows(PriorityHeader._make(head).rows, self.limits.max_sample)
        a = _views(data, PRIORITY_HEADER.size, _priority_fields(rows))
        _check_within(a["index"], "index", 0, _INT64_MAX)
        _check_within(a["generation"], "generation", 0, _INT64_MAX)
        _check_finite(a["priorities"], "priorities")
        if a["priorities"].min() < 0.0:
            raise DecodeError("value", "priorities: expected values >= 0")
        return Priorities(**a)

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
                "weight": _wire("weight", info.weight, _F32), "q": _wire("q", info.q, _F64),
                "state": _encode_state(sample.state),
                "next_state": _encode_state(sample.next_state), "agent": _wire("agent", sample.agent, _I64),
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
        index = _array(body["index"], "index", _I64, (None,), lim.max_sample)
        rows = (len(index),)
        a = {name: _array(body[name], name, dtype, rows) for name, dtype in (
            ("generation", _I64), ("weight", _F32), ("q", _F64), ("agent", _I64), ("action", _I64), ("reward", _F32),
            ("discount", _F32), ("version", _I64),
        )}
        for name, high in (("generation", _INT64_MAX), ("version", _INT64_MAX), ("agent", lim.n_agents - 1),
                           ("action", 7)):
            _check_within(a[name], name, 0, high)
        _check_within(index, "index", 0, _INT64_MAX)
        for name in ("weight", "q", "reward", "discount"):
            _check_finite(a[name], name)
        if not a["q"].min() > 0.0:
            raise DecodeError("value", "q: expected sampling masses > 0")
        return request_id, Sample(
            info=SampleInfo(index=index, generation=a["generation"], weight=a["weight"], q=a["q"]),
            state=self._decode_state(body["state"], "state", rows[0]),
            next_state=self._decode_state(body["next_state"], "next_state", rows[0]), agent=a["agent"],
            action=a["action"], reward=a["reward"], discount=a["discount"], version=a["version"],
        )

    def _decode_state(self, value, name: str, rows: int) -> StepState:
        """A StepState of `rows` rows with cells on the map, from its msgpack map."""
        _keys(value, _STATE_KEYS, name)
        lim = self.limits
        n, map_shape = lim.n_agents, (rows, lim.height, lim.width)
        state = StepState(
            idleness=_array(value["idleness"], f"{name}.idleness", _U8, map_shape),
            estimate=_array(value["estimate"], f"{name}.estimate", _U8, map_shape),
            positions=_array(value["positions"], f"{name}.positions", _I16, (rows, n, 2)),
            active=_array(value["active"], f"{name}.active", _BOOL, (rows, n)),
            trail=_array(value["trail"], f"{name}.trail", _I16, (rows, n, lim.trail_length, 2)),
        )
        self._check_cells(state.positions, state.trail, name)
        return state

    # ------------------------------------------------------------------ replay status
    def encode_status(self, status: ReplayStatus, request_id: int) -> bytes:
        """A replay shard's answer to request `request_id` on its status key: its mass, smallest mass, size and readiness."""
        return _pack(
            "replay_status", id=int(request_id), mass=float(status.mass), min_q=float(status.min_q),
            size=int(status.size), ready=bool(status.ready),
        )

    def decode_status(self, data: bytes) -> tuple[int, ReplayStatus]:
        """(request_id, status) with a finite mass >= 0, min_q > 0 (+inf: empty), size >= 0, or DecodeError."""
        msg = _unpack(data, "replay_status", _STATUS_KEYS, self.limits.max_message_bytes)
        mass, min_q, ready = msg["mass"], msg["min_q"], msg["ready"]
        if type(mass) is not float or not 0.0 <= mass < math.inf:
            raise DecodeError("value", f"mass: expected a finite float >= 0, got {mass!r}")
        if type(min_q) is not float or not min_q > 0.0:
            raise DecodeError("value", f"min_q: expected a float > 0, got {min_q!r}")
        if type(ready) is not bool:
            raise DecodeError("value", f"ready: expected a bool, got {ready!r}")
        status = ReplayStatus(mass=mass, min_q=min_q, size=_int(msg, "size"), ready=ready)
        return _int(msg, "id"), status

    # ------------------------------------------------------------------ credits
    def encode_credits(self, share: int, next_seq: np.ndarray) -> bytes:
        """Insert credits: each worker's `share` of the headroom and, per worker, the next sequence number expected."""
        return _pack("credits", share=int(share), next_seq=_wire("next_seq", next_seq, _I64))

    def decode_credits(self, data: bytes) -> Credits:
        """A share >= 0 and 1..max_workers sequence numbers >= 0, or DecodeError."""
        lim = self.limits
        msg = _unpack(data, "credits", _CREDIT_KEYS, lim.max_message_bytes)
        share = _int(msg, "share")
        next_seq = _array(msg["next_seq"], "next_seq", _I64, (None,), lim.max_workers)
        _check_within(next_seq, "next_seq", 0, _INT64_MAX)
        return Credits(share=share, next_seq=next_seq)

    # ------------------------------------------------------------------ VAE examples
    def encode_vae_examples(self, worker: int, visited: np.ndarray, samples: np.ndarray, truth: np.ndarray) -> bytes:
        """A worker's VAE training examples: visit masks, sample maps and ground truths, (R, H, W) each."""
        return _pack(
            "vae_examples", worker=int(worker), visited=_wire("visited", visited, _BOOL),
            samples=_wire("samples", samples, _F32), truth=_wire("truth", truth, _F32),
        )

    def decode_vae_examples(self, data: bytes) -> VAEExamples:
        """1..max_lakes examples on the height x width map with finite maps in [0, 1], or DecodeError."""
        lim = self.limits
        msg = _unpack(data, "vae_examples", _VAE_EXAMPLE_KEYS, lim.max_message_bytes)
        worker = _int(msg, "worker")
        visited = _array(msg["visited"], "visited", _BOOL, (None, lim.height, lim.width), lim.max_lakes)
        maps = {}
        for name in ("samples", "truth"):
            values = _array(msg[name], name, _F32, visited.shape)
            _check_finite(values, name)
            if values.min() < 0.0 or values.max() > 1.0:
                raise DecodeError("value", f"{name}: expected values in [0, 1]")
            maps[name] = values
        return VAEExamples(worker=worker, visited=visited, **maps)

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


# ---------------------------------------------------------------------- frames
def _priority_fields(rows: int) -> tuple:
    """(name, dtype, shape) of a priority-update frame's arrays, in frame order."""
    return ("index", _I64, (rows,)), ("generation", _I64, (rows,)), ("priorities", _F64, (rows,))


def _frame(header: struct.Struct, fields: tuple, arrays: dict, layout: tuple) -> bytes:
    """The header packed from `fields`, then each array of `layout` in its wire dtype; ValueError where one misfits."""
    try:
        pieces = [header.pack(*fields)]
    except struct.error as error:
        raise ValueError(f"frame header {fields[3:]}: {error}") from error
    for name, dtype, shape in layout:
        array = _wire_array(name, arrays[name], dtype)
        if array.shape != shape:
            raise ValueError(f"{name}: shape {array.shape}, expected {shape}")
        pieces.append(np.ascontiguousarray(array).data)
    return b"".join(pieces)


def _header(data: bytes, header: struct.Struct, kind: int, max_bytes: int) -> tuple[bytes, tuple]:
    """(`data` as immutable bytes, its header's fields), after the checks of size, magic, version and kind."""
    if len(data) > max_bytes:
        raise DecodeError("oversized", f"{len(data)} bytes > {max_bytes}")
    data = data if type(data) is bytes else bytes(data)  # views of a mutable buffer would change with it
    if len(data) < _PREFIX.size or not data.startswith(MAGIC):
        raise DecodeError("malformed", f"not a frame: its first bytes are {data[:_PREFIX.size]!r}")
    _, frame_kind, schema = _PREFIX.unpack_from(data)
    if schema != SCHEMA_VERSION:
        raise DecodeError("version", f"schema version {schema}, expected {SCHEMA_VERSION}")
    if frame_kind != kind:
        raise DecodeError("kind", f"frame kind {frame_kind}, expected {kind}")
    if len(data) < header.size:
        raise DecodeError("malformed", f"{len(data)} bytes: cut short in the {header.size}-byte header")
    return data, header.unpack_from(data)


def _rows(rows: int, max_rows: int) -> int:
    """The header's row count, or DecodeError outside 1..max_rows."""
    if not 1 <= rows <= max_rows:
        raise DecodeError("shape", f"{rows} rows, expected 1..{max_rows}")
    return rows


def _views(data: bytes, at: int, layout: tuple) -> dict[str, np.ndarray]:
    """Read-only views of the arrays of `layout` from offset `at`, once `data` has exactly their length."""
    sizes = [math.prod(shape) * dtype.itemsize for _, dtype, shape in layout]
    if len(data) != at + sum(sizes):
        raise DecodeError("malformed", f"{len(data)} bytes, a frame of these rows has {at + sum(sizes)}")
    views = {}
    for (name, dtype, shape), size in zip(layout, sizes):
        views[name] = np.ndarray(shape, dtype, data, at)  # over immutable bytes: read-only
        at += size
    return views


# ---------------------------------------------------------------------- value checks
#: The bytes of bools and of actions (-1..7 as int8): bytes.translate deletes them, and anything left is a bad value.
_BOOL_BYTES, _ACTION_BYTES = b"\x00\x01", bytes(range(8)) + b"\xff"


def _check_bools(array: np.ndarray, name: str) -> None:
    if array.tobytes().translate(None, _BOOL_BYTES):
        raise DecodeError("value", f"{name}: bool bytes other than 0 and 1")


def _on_map(cells: np.ndarray, height: int, width: int) -> bool:
    """Whether every (row, col) int16 pair in `cells` lies on the map (a negative one, read as uint16, is past it)."""
    cells = cells.view(np.uint16).reshape(-1, 2)
    return not cells.size or bool(cells[:, 0].max() < height and cells[:, 1].max() < width)


def _check_within(array: np.ndarray, name: str, low: int, high: int) -> None:
    if array.size and (array.min() < low or array.max() > high):
        raise DecodeError("value", f"{name}: expected values in [{low}, {high}]")


def _check_finite(array: np.ndarray, name: str) -> None:
    if not np.isfinite(array).all():
        raise DecodeError("non_finite", f"{name}: NaN or infinite values")


# ---------------------------------------------------------------------- msgpack messages
def _pack(kind: str, **fields) -> bytes:
    return msgpack.packb({"v": SCHEMA_VERSION, "k": kind, **fields}, use_bin_type=True)


def _encode_state(state: StepState) -> dict:
    return {
        "idleness": _wire("idleness", state.idleness, _U8), "estimate": _wire("estimate", state.estimate, _U8),
        "positions": _wire("positions", state.positions, _I16), "active": _wire("active", state.active, _BOOL),
        "trail": _wire("trail", state.trail, _I16),
    }


def _wire(name: str, values, dtype: np.dtype) -> dict:
    """The array map of `values` in the wire dtype; ValueError when integer or bool values do not fit it."""
    array = np.ascontiguousarray(_wire_array(name, values, dtype))
    return {"b": array.data, "d": dtype.str, "s": list(array.shape)}


def _wire_array(name: str, values, dtype: np.dtype) -> np.ndarray:
    """`values` as an array of the wire dtype; ValueError when integer or bool values do not fit it."""
    array = np.asarray(values)
    if array.dtype != dtype:
        cast = array.astype(dtype)
        if dtype.kind != "f" and not np.array_equal(cast, array):
            raise ValueError(f"{name}: values do not fit {dtype}")
        array = cast
    return array


#: How every message is unpacked (with a max_bin_len of its size limit).
_UNPACK_OPTIONS = dict(raw=False, strict_map_key=True, max_str_len=64, max_array_len=8, max_map_len=16, max_ext_len=0)


def _unpack(data: bytes, kind: str, keys: frozenset, max_bytes: int) -> dict:
    """The top-level map of a `kind` message with exactly `keys`, after the size, version and kind checks."""
    if len(data) > max_bytes:
        raise DecodeError("oversized", f"{len(data)} bytes > {max_bytes}")
    try:
        msg = msgpack.unpackb(data, max_bin_len=max_bytes, **_UNPACK_OPTIONS)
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
    """A read-only array from its map: exact dtype, `shape` (a leading None: 1..max_rows rows), whole bytes."""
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
    array = np.frombuffer(data, dtype=dtype).reshape(shape)
    if dtype == _BOOL:
        _check_bools(array, name)
    return array
