"""The wire format: strict, versioned msgpack messages whose arrays travel as raw bytes, checked before use."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import operator
import threading
from dataclasses import dataclass

import msgpack
import numpy as np

from distpatrol.transport import checks, screen, skim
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
_DTYPE_STR = {dtype: dtype.str for dtype in (_U8, _I8, _I16, _I64, _F32, _F64, _BOOL)}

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
_CREDIT_KEYS = frozenset({"v", "k", "share", "next_seq"})
_VAE_EXAMPLE_KEYS = frozenset({"v", "k", "worker", "visited", "samples", "truth"})


class DecodeError(ValueError):
    """A message that must be dropped; `reason` is one of REASONS, or "worker" or "duplicate" for a StepBatch refused on
    its sender's header (`Codec.read_step_batch`)."""

    __slots__ = ()
    # Made as DecodeError(reason, detail), kept in `args` by the base class: quicker than an __init__ of our own.
    reason = property(lambda self: self.args[0], doc="Why, in a word.")
    detail = property(lambda self: self.args[1], doc="What was wrong, for people.")

    def __str__(self) -> str:
        return f"{self.args[0]}: {self.args[1]}"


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
    """Rejected messages by reason, for receivers' stats and metrics (thread-safe).

    Each thread counts in a tally of its own, with no lock on the way (floods of refusals come on
    Zenoh's network threads); `counts` sums the tallies. A tally outlives its thread.
    """

    def __init__(self):
        self._mine = threading.local()
        self._tallies: list[dict[str, int]] = []
        self._lock = threading.Lock()

    def add(self, reason: str) -> None:
        """Count one message dropped for `reason`."""
        try:
            tally = self._mine.tally
        except AttributeError:  # this thread's first
            tally = self._mine.tally = {}
            with self._lock:
                self._tallies.append(tally)
        tally[reason] = tally.get(reason, 0) + 1

    @property
    def counts(self) -> dict[str, int]:
        """Messages dropped by reason, all threads' (a new dict)."""
        with self._lock:
            tallies = [dict(tally) for tally in self._tallies]  # each copied whole: the GIL holds for a dict's copy
        out: dict[str, int] = {}
        for tally in tallies:
            for reason, count in tally.items():
                out[reason] = out.get(reason, 0) + count
        return out

    @property
    def total(self) -> int:
        """Messages dropped, all reasons."""
        return sum(self.counts.values())

    def __repr__(self) -> str:
        return f"DropCounts({self.counts})"


class Codec:
    """Encodes the seven messages and decodes them strictly against `Limits`.

    Every message is a msgpack map `{"v": SCHEMA_VERSION, "k": kind, ...}` with exactly its keys;
    an array is `{"b": raw bytes, "d": numpy dtype string, "s": shape}`. Encoders convert to the
    wire dtypes (refusing integer values that do not fit); decoders check sizes, keys, dtypes,
    shapes and values before building anything, raise DecodeError otherwise, and return read-only
    arrays backed by bytes objects of their own (never the input buffer).

    Decoding is on the replay's ingest path, where each numpy call on a small array costs
    microseconds, so a decoder makes few: each array map is compared with the one expected at its
    row count (`_Field`s, cached by row count) and viewed in one call, bool bytes are checked with
    `bytes.translate`, and values in compiled passes (`checks`, a StepBatch's all in one; call
    `warm_up` before serving). A map that is not exactly as expected goes to `_array`, which names
    the fault. A message with several faults is rejected for the first in field order.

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
        self._rows: dict[int, _Rows] = {}
        self._layouts: dict[int, _StepLayout] = {}
        self._priority_layouts: dict[int, _PriorityLayout] = {}
        own = (limits.max_message_bytes, SCHEMA_VERSION, limits.height, limits.width, limits.max_lakes, limits.max_sample)
        self._screen_spec = screen.pack_spec(own, *_skim_spec(self._rows_of(1)))
        """The limits, and the arrays' dtype strings, shapes (past the rows), ranks and item sizes, for `screen`."""
        self._skim_spec = screen.unpack_spec(self._screen_spec)[1:]
        """The same arrays, for skim.read."""
        self._no_layout = _NoLayout(self._screen_spec)
        self._words: dict[int, tuple[str, str]] = {}
        """The reason and detail of each StepBatch refusal by the screen's code and which (code * _WHICH + which)."""
        self._priority_words: dict[int, tuple[str, str]] = {}
        """The same for priority updates."""

    def warm_up(self) -> None:
        """Load the decoders' compiled checks now, so that the first message served does not wait for them.

        The first call in a process loads them from numba's cache (well under a second), or compiles
        them where there is none yet (seconds); later calls cost microseconds. It decodes one message
        of each kind with arrays (of one row, on a 1 x 1 map), and a StepBatch whose last array has
        the wrong shape (its values are then checked one array at a time), so every check is called
        as the decoders call it; and the StepBatch and the priority update skimmed and through msgpack, as
        messages in another key order are read.
        """
        codec = Codec(Limits(n_agents=1, height=1, width=1, trail_length=1))
        zeros = np.zeros(1, np.int64)
        flags, floats = np.ones((1, 1), bool), np.zeros(1, np.float32)
        state = StepState(
            idleness=np.zeros((1, 1, 1), np.uint8), estimate=np.zeros((1, 1, 1), np.uint8),
            positions=np.zeros((1, 1, 2), np.int16), active=flags, trail=np.zeros((1, 1, 1, 2), np.int16),
        )
        batch = StepBatch(
            worker=0, seq=0, version=0, lakes=zeros, first=flags[0], state=state, actions=np.zeros((1, 1), np.int8),
            rewards=floats[None], terminated=flags, valid=flags,
        )
        sample = Sample(
            info=SampleInfo(index=zeros, generation=zeros, weight=floats), state=state, next_state=state,
            agent=zeros, action=zeros, reward=floats, discount=floats, version=zeros,
        )
        codec.decode_step_batch(codec.encode_step_batch(batch))
        codec._skim_step_batch(codec.encode_step_batch(batch))  # as a message in another key order is read...
        codec._unpack_step_batch(codec.encode_step_batch(batch))  # ...and one that skim leaves to msgpack
        wrong = codec.encode_step_batch(dataclasses.replace(batch, valid=np.ones((1, 2), bool)))
        for decode in (codec.decode_step_batch, codec._unpack_step_batch):  # skimmed, and through msgpack
            try:
                decode(wrong)
            except DecodeError:
                pass
        codec.decode_sample(codec.encode_sample(sample, request_id=0))
        update = codec.encode_priorities(zeros, zeros, np.ones(1))
        codec.decode_priorities(update)  # in place, skimmed as a message in another key order is...
        codec._skim_priorities(update)
        codec._unpack_priorities(update)  # ...and through msgpack
        codec.decode_credits(codec.encode_credits(0, zeros))

    # ------------------------------------------------------------------ step batches
    def encode_step_batch(self, batch: StepBatch) -> bytes:
        """A worker's StepBatch, in the canonical layout of its row count (`_StepLayout`) where its arrays fit one."""
        rows = len(batch.lakes)
        if 1 <= rows <= self.limits.max_lakes:
            layout = self._step_layout(rows)
            state = batch.state
            arrays = (
                batch.lakes, batch.first, state.idleness, state.estimate, state.positions, state.active, state.trail,
                batch.actions, batch.rewards, batch.terminated, batch.valid,
            )
            pieces = layout.pieces(arrays)
            if pieces is not None:
                pieces.append(_pack_ints(int(batch.worker), int(batch.seq), int(batch.version)))
                return b"".join(pieces)
        return _pack(
            "step_batch", worker=int(batch.worker), seq=int(batch.seq), version=int(batch.version),
            lakes=_wire("lakes", batch.lakes, _I64), first=_wire("first", batch.first, _BOOL),
            state=self._encode_state(batch.state), actions=_wire("actions", batch.actions, _I8),
            rewards=_wire("rewards", batch.rewards, _F32), terminated=_wire("terminated", batch.terminated, _BOOL),
            valid=_wire("valid", batch.valid, _BOOL),
        )

    def decode_step_batch(self, data: bytes) -> StepBatch:
        """A StepBatch of 1..max_lakes distinct lakes in [0, max_lakes), or DecodeError (`read_step_batch`, raised)."""
        batch = self.read_step_batch(data)
        if type(batch) is DecodeError:
            raise batch
        return batch

    def read_step_batch(self, data: bytes, worker: int = screen.ANY_WORKER, next_seq: int = 0) -> StepBatch | DecodeError:
        """`decode_step_batch` for receivers: the DecodeError of a refused message is returned, not raised.

        One compiled call (`screen.step_batch`) judges a message: in the canonical layout (what
        `encode_step_batch` writes) it is checked and viewed in place; in any other it is skimmed
        (`skim`), or left to msgpack and the checks field by field; all name the fault of a message
        as the msgpack path does. Given the sender's `worker` id (a negative one: no worker, so every
        batch is another's), a canonical batch of another worker (reason "worker") or with a
        sequence number in (0, next_seq) ("duplicate") is refused on its header, its arrays unread.
        """
        if type(data) is not bytes:
            return _returned(self._unpack_step_batch, data)
        lim = self.limits
        if len(data) <= lim.max_message_bytes and data.startswith(_STEP_HEAD):  # nothing to refuse unparsed
            rows = _peek_rows(data)
            layout = self._step_layout(rows) if rows is not None and 1 <= rows <= lim.max_lakes else self._no_layout
        else:
            error = _unparsed_fault(data, lim.max_message_bytes)  # quicker than a compiled call
            if error is not None:
                return error
            layout = self._no_layout
        code, which, w, s, v = screen.step_batch(data, worker, next_seq, layout.screen_table)
        if code == screen.IN_PLACE:
            lakes, first, idleness, estimate, positions, active, trail, actions, rewards, terminated, valid = layout.views(data)
            state = StepState(idleness, estimate, positions, active, trail)
            return StepBatch(w, s, v, lakes, first, state, actions, rewards, terminated, valid)
        words = self._words.get(code * _WHICH + which)
        if words is not None:  # a refusal like one before
            return DecodeError(*words)
        return self._step_refusal(code, which, data, layout)

    def _step_refusal(self, code: int, which: int, data: bytes, layout: _Layout | _NoLayout) -> StepBatch | DecodeError:
        """`read_step_batch` past the screen, for a message not read in place and unlike any refused before."""
        if code == screen.SKIMMED:
            return self._skim_step_batch(data)
        if code == skim.FALLBACK:
            return _returned(self._unpack_step_batch, data)
        if code == checks.TRUNCATED:  # a prefix of the layout: msgpack would find it incomplete
            return DecodeError("malformed", f"cut short: {len(data)} bytes, a StepBatch of this layout has {layout.end}+")
        if code == screen.WORKER:
            error = DecodeError("worker", "a batch of another worker than its key's")
        elif code == screen.DUPLICATE:
            error = DecodeError("duplicate", "a sequence number taken in already")
        else:
            error = self._skim_fault(code, which)
        self._words[code * _WHICH + which] = error.args  # a few dozen (code, which) exist
        return error

    def _unpack_step_batch(self, data: bytes) -> StepBatch:
        """`decode_step_batch` through msgpack, the reference that `_skim_step_batch` and the in-place read follow."""
        lim = self.limits
        msg = _unpack(data, "step_batch", _STEP_KEYS, lim.max_message_bytes)
        worker, seq, version = _int(msg, "worker"), _int(msg, "seq"), _int(msg, "version")
        state = self._decode_state(msg["state"], "state", max_rows=lim.max_lakes, check_cells=False)
        fields = self._rows_of(len(state.active))
        # The arrays' maps first, then their values in one compiled pass. At a fault, the values decoded
        # before it are checked (`_check_step_values`), so the reason is the first fault's in field order.
        lakes = actions = rewards = None
        try:
            lakes = _take(msg["lakes"], fields.lakes)
            actions = _take(msg["actions"], fields.actions)
            first = _take(msg["first"], fields.first)
            rewards = _take(msg["rewards"], fields.rewards)
            terminated, valid = _take(msg["terminated"], fields.terminated), _take(msg["valid"], fields.valid)
        except DecodeError:
            self._check_step_values(state, lakes, actions, rewards)
            raise
        if checks.step_batch_fault(
            state.positions, state.trail, lim.height, lim.width, lakes, lim.max_lakes, actions, rewards
        ) != checks.OK:
            self._check_step_values(state, lakes, actions, rewards)  # raises the fault's DecodeError
        # Positional (quicker): the round-trip tests pin StepBatch's field order.
        return StepBatch(worker, seq, version, lakes, first, state, actions, rewards, terminated, valid)

    def _skim_step_batch(self, data: bytes) -> StepBatch | DecodeError | None:
        """The StepBatch as `skim` reads it straight from the bytes, None where it leaves the message to msgpack,
        or the DecodeError of the fault the msgpack path would find first."""
        lim = self.limits
        view = _ndarray((len(data),), _U8, data)
        code, which, info = skim.read(view, lim.max_message_bytes, screen.STEP_KIND, *self._skim_spec,
                                      SCHEMA_VERSION, lim.height, lim.width, lim.max_lakes)
        if code == skim.FALLBACK:
            return None
        if code != checks.OK:
            return self._skim_fault(code, which)
        layout = self._step_layout(which)
        arrays = []
        for f, spec in enumerate(layout.fields):
            array = np.ndarray(spec.shape, spec.dtype, data, skim.array_at(info, f))
            if not array.flags.aligned:  # as compiled code expects
                array = array.copy()
                array.flags.writeable = False
            arrays.append(array)
        lakes, first, idleness, estimate, positions, active, trail, actions, rewards, terminated, valid = arrays
        worker, seq, version = map(int, skim.ints(view, info))
        state = StepState(idleness, estimate, positions, active, trail)
        return StepBatch(worker, seq, version, lakes, first, state, actions, rewards, terminated, valid)

    def _skim_fault(self, code: int, which: int) -> DecodeError:
        """The DecodeError of a skim.read code, for field `which` (skim.FIELDS, or the ints' 0..2)."""
        if code < skim.FALLBACK:
            return self._step_fault(code)
        if code == skim.INT_VALUE:
            return DecodeError("value", f"{('worker', 'seq', 'version')[which]}: expected an int in [0, {_INT64_MAX}]")
        name = skim.FIELDS[which] if which >= 0 else (None, "state")[-1 - which]
        return _skimmed_fault(code, name, "step_batch", {None: _STEP_KEYS, "state": _STATE_KEYS}.get(name, _ARRAY_KEYS))

    def _check_step_values(self, state: StepState, lakes, actions, rewards) -> None:
        """Check, in field order, the values of a StepBatch's cells and of its arrays decoded so far (not None)."""
        self._check_cells(state, "state")
        if lakes is not None and not checks.distinct_below(lakes, self.limits.max_lakes):
            raise self._step_fault(checks.LAKES)
        if actions is not None and not checks.within(actions, -1, 7):
            raise self._step_fault(checks.ACTIONS)
        if rewards is not None:
            _finite(rewards, "rewards")

    def _step_fault(self, fault: int) -> DecodeError:
        """The DecodeError of a StepBatch value fault (a `checks` code), worded as the field-by-field checks word it."""
        lim = self.limits
        if fault in (checks.POSITIONS, checks.TRAIL):
            return _cells_error("state", fault, lim.height, lim.width)
        if fault == checks.LAKES:
            return DecodeError("value", f"lakes: expected distinct indices in [0, {lim.max_lakes})")
        if fault == checks.ACTIONS:
            return DecodeError("value", "actions: expected values in [-1, 7]")
        if fault == checks.REWARDS:
            return _non_finite("rewards")
        return _bad_bools(_BOOL_FIELDS[fault])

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
        rows = _row_count(body["index"], "index", _I64, (), lim.max_sample)
        fields = self._rows_of(rows)
        index = _nonnegative(_take(body["index"], fields.index), "index")
        agent = _take(body["agent"], fields.agent)
        action = _take(body["action"], fields.action)
        if not checks.within(agent, 0, lim.n_agents - 1):
            raise DecodeError("value", f"agent: expected values in [0, {lim.n_agents})")
        if not checks.within(action, 0, 7):
            raise DecodeError("value", "action: expected values in [0, 8)")
        info = SampleInfo(
            index=index, generation=_nonnegative(_take(body["generation"], fields.generation), "generation"),
            weight=_finite(_take(body["weight"], fields.weight), "weight"),
        )
        sample = Sample(
            info=info, state=self._decode_state(body["state"], "state", rows=rows),
            next_state=self._decode_state(body["next_state"], "next_state", rows=rows), agent=agent, action=action,
            reward=_finite(_take(body["reward"], fields.reward), "reward"),
            discount=_finite(_take(body["discount"], fields.discount), "discount"),
            version=_nonnegative(_take(body["version"], fields.version), "version"),
        )
        return request_id, sample

    # ------------------------------------------------------------------ priorities
    def encode_priorities(self, index: np.ndarray, generation: np.ndarray, priorities: np.ndarray) -> bytes:
        """New priorities of the slots `index` sampled at `generation`, in the canonical layout where they fit one."""
        rows = len(index)
        if 1 <= rows <= self.limits.max_sample:
            pieces = self._priority_layout(rows).pieces((index, generation, priorities))
            if pieces is not None:
                return b"".join(pieces)
        return _pack(
            "priorities", index=_wire("index", index, _I64), generation=_wire("generation", generation, _I64),
            priorities=_wire("priorities", priorities, _F64),
        )

    def decode_priorities(self, data: bytes) -> Priorities:
        """1..max_sample slots with finite priorities >= 0, or DecodeError (`read_priorities`, raised)."""
        update = self.read_priorities(data)
        if type(update) is DecodeError:
            raise update
        return update

    def read_priorities(self, data: bytes) -> Priorities | DecodeError:
        """`decode_priorities` for receivers: the DecodeError returned, not raised.

        Judged like a StepBatch (`screen.priorities`): read in place in the canonical layout; any other
        message is skimmed (`skim.read_priorities`), or goes through msgpack, with the same reason for a refusal.
        """
        if type(data) is not bytes:
            return _returned(self._unpack_priorities, data)
        lim = self.limits
        if len(data) <= lim.max_message_bytes and data.startswith(_PRIORITY_HEAD):
            rows = _peek_rows(data, _PRIORITY_HEAD, _PRIORITY_ROWS_AT)
            layout = self._priority_layout(rows) if rows is not None and 1 <= rows <= lim.max_sample else self._no_layout
        else:
            error = _unparsed_fault(data, lim.max_message_bytes)
            if error is not None:
                return error
            layout = self._no_layout
        code, which = screen.priorities(data, layout.screen_table)
        if code == screen.IN_PLACE:
            return Priorities(*layout.views(data))
        words = self._priority_words.get(code * _WHICH + which)
        if words is not None:
            return DecodeError(*words)
        if code == screen.SKIMMED:
            return self._skim_priorities(data)
        if code == skim.FALLBACK:
            return _returned(self._unpack_priorities, data)
        if code == checks.TRUNCATED:
            return DecodeError("malformed", f"cut short: {len(data)} bytes, a priority update of this layout has {layout.end}")
        error = _priorities_fault(code, which)
        self._priority_words[code * _WHICH + which] = error.args
        return error

    def _skim_priorities(self, data: bytes) -> Priorities | DecodeError | None:
        """The update as `skim.read_priorities` reads it from the bytes, None where it leaves the message to msgpack, or
        the DecodeError of the fault the msgpack path would find first."""
        view = _ndarray((len(data),), _U8, data)
        code, which, info = skim.read_priorities(
            view, self.limits.max_message_bytes, screen.PRIORITIES_KIND, SCHEMA_VERSION, self.limits.max_sample
        )
        if code == skim.FALLBACK:
            return None
        if code != checks.OK:
            return _priorities_fault(code, which)
        arrays = []
        for field, dtype in enumerate((_I64, _I64, _F64)):
            array = np.ndarray((which,), dtype, data, skim.priorities_array_at(info, field))
            if not array.flags.aligned:  # as compiled code expects
                array = array.copy()
                array.flags.writeable = False
            arrays.append(array)
        return Priorities(*arrays)

    def _unpack_priorities(self, data: bytes) -> Priorities:
        """`decode_priorities` through msgpack, the reference that the in-place read follows."""
        lim = self.limits
        msg = _unpack(data, "priorities", _PRIORITY_KEYS, lim.max_message_bytes)
        rows = _row_count(msg["index"], "index", _I64, (), lim.max_sample)
        fields = self._rows_of(rows)
        index = _nonnegative(_take(msg["index"], fields.index), "index")
        priorities = _take(msg["priorities"], fields.priorities)
        fault = checks.priorities_fault(priorities)
        if fault == checks.NON_FINITE:
            raise _non_finite("priorities")
        if fault == checks.NEGATIVE:
            raise DecodeError("value", "priorities: expected values >= 0")
        generation = _nonnegative(_take(msg["generation"], fields.generation), "generation")
        return Priorities(index=index, generation=generation, priorities=priorities)

    # ------------------------------------------------------------------ credits
    def encode_credits(self, share: int, next_seq: np.ndarray) -> bytes:
        """Insert credits: each worker's `share` of the headroom and, per worker, the next sequence number expected."""
        return _pack("credits", share=int(share), next_seq=_wire("next_seq", next_seq, _I64))

    def decode_credits(self, data: bytes) -> Credits:
        """A share >= 0 and 1..max_workers sequence numbers >= 0, or DecodeError."""
        lim = self.limits
        msg = _unpack(data, "credits", _CREDIT_KEYS, lim.max_message_bytes)
        share = _int(msg, "share")
        next_seq = _nonnegative(_array(msg["next_seq"], "next_seq", _I64, (None,), lim.max_workers), "next_seq")
        return Credits(share=share, next_seq=next_seq)

    # ------------------------------------------------------------------ VAE examples
    def encode_vae_examples(self, worker: int, visited: np.ndarray, samples: np.ndarray, truth: np.ndarray) -> bytes:
        """A worker's VAE training examples: visit masks, sample maps and ground truths, (R, H, W) each."""
        return _pack(
            "vae_examples", worker=int(worker), visited=_wire("visited", visited, _BOOL),
            samples=_wire("samples", samples, _F32), truth=_wire("truth", truth, _F32),
        )

    def decode_vae_examples(self, data: bytes) -> VAEExamples:
        """1..max_lakes examples on the height x width map with finite maps in [0, 1], or DecodeError.

        A low-rate message: its values are checked with numpy, not with compiled checks.
        """
        lim = self.limits
        msg = _unpack(data, "vae_examples", _VAE_EXAMPLE_KEYS, lim.max_message_bytes)
        worker = _int(msg, "worker")
        tail = (lim.height, lim.width)
        visited = _array(msg["visited"], "visited", _BOOL, (None, *tail), lim.max_lakes)
        maps = {}
        for name in ("samples", "truth"):
            values = _array(msg[name], name, _F32, visited.shape)
            if not np.isfinite(values).all():
                raise DecodeError("non_finite", f"{name}: NaN or infinite values")
            if values.min() < 0.0 or values.max() > 1.0:
                raise DecodeError("value", f"{name}: expected values in [0, 1]")
            maps[name] = values
        return VAEExamples(worker=worker, visited=visited, **maps)

    # ------------------------------------------------------------------ weights
    def encode_weights(self, msg: WeightsMsg, net: str) -> bytes:
        """Versioned weights of `net` ("qnet" or "vae") with the sha256 of the blob."""
        blob = bytes(msg.blob)
        fields = {"net": net, "version": int(msg.version), "sha256": hashlib.sha256(blob).digest(), "blob": blob}
        # Not _pack: its Packer would keep a buffer the size of the largest blob for the thread's life.
        return msgpack.packb({"v": SCHEMA_VERSION, "k": "weights", **fields}, use_bin_type=True)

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
        return {
            "idleness": _wire("idleness", state.idleness, _U8), "estimate": _wire("estimate", state.estimate, _U8),
            "positions": _wire("positions", state.positions, _I16), "active": _wire("active", state.active, _BOOL),
            "trail": _wire("trail", state.trail, _I16),
        }

    def _decode_state(
        self, value, name: str, *, rows: int | None = None, max_rows: int = 0, check_cells: bool = True
    ) -> StepState:
        """A StepState of `rows` rows (or of 1..max_rows, read from its idleness), with cells on the map."""
        _keys(value, _STATE_KEYS, name)
        if rows is None:
            rows = _row_count(value["idleness"], f"{name}.idleness", _U8, self._state_tail["idleness"][1], max_rows)
        idleness, estimate, positions, active, trail = self._rows_of(rows).states[name]
        state = StepState(
            _take(value["idleness"], idleness), _take(value["estimate"], estimate),
            _take(value["positions"], positions), _take(value["active"], active), _take(value["trail"], trail),
        )
        if check_cells:
            self._check_cells(state, name)
        return state

    def _check_cells(self, state: StepState, name: str) -> None:
        height, width = self.limits.height, self.limits.width
        fault = checks.cells_fault(state.positions, state.trail, height, width)
        if fault != checks.OK:
            raise _cells_error(name, fault, height, width)

    def _step_layout(self, rows: int) -> _StepLayout:
        """The canonical layout of StepBatches of `rows` lakes (cached like `_rows_of`)."""
        layout = self._layouts.get(rows)
        if layout is None:
            fields = self._rows_of(rows)
            layout = _StepLayout(self._screen_spec, fields.lakes, fields.first, *fields.states["state"], fields.actions,
                                 fields.rewards, fields.terminated, fields.valid)
            if len(self._layouts) < _CACHED_ROW_COUNTS:
                self._layouts[rows] = layout
        return layout

    def _priority_layout(self, rows: int) -> _PriorityLayout:
        """The canonical layout of priority updates of `rows` slots (cached like `_rows_of`)."""
        layout = self._priority_layouts.get(rows)
        if layout is None:
            fields = self._rows_of(rows)
            layout = _PriorityLayout(self._screen_spec, fields.index, fields.generation, fields.priorities)
            if len(self._priority_layouts) < _CACHED_ROW_COUNTS:
                self._priority_layouts[rows] = layout
        return layout

    def _rows_of(self, rows: int) -> _Rows:
        """The expected array maps of messages with `rows` rows (cached for a few row counts)."""
        fields = self._rows.get(rows)
        if fields is None:
            fields = _Rows(self._state_tail, rows)
            if len(self._rows) < _CACHED_ROW_COUNTS:
                self._rows[rows] = fields
        return fields


#: More than the values of the screen's `which` (-2..10) for a refusal: the key of its words is code * _WHICH + which.
_WHICH = 16
#: Row counts whose expected maps a Codec keeps (messages of other counts build theirs each time).
_CACHED_ROW_COUNTS = 64
#: Called as _ndarray(shape, dtype, buffer): a read-only view of bytes, faster than np.frombuffer + reshape.
_ndarray = np.ndarray
#: What bytes.translate(None, ...) deletes from a bool array's bytes: anything left is a bad value.
_BOOL_BYTES = b"\x00\x01"


class _Field:
    """An array map that `_take` expects: dtype, shape and byte length; `name` for `_array`'s messages."""

    __slots__ = ("name", "dtype", "dtype_str", "shape", "dims", "types", "no_ones", "nbytes", "boolean")

    def __init__(self, name: str, dtype: np.dtype, shape: tuple):
        self.name, self.dtype, self.dtype_str, self.shape = name, dtype, dtype.str, shape
        self.dims, self.types, self.no_ones = list(shape), [int] * len(shape), 1 not in shape
        self.nbytes, self.boolean = math.prod(shape) * dtype.itemsize, dtype == _BOOL


class _Rows:
    """Every message's expected array maps at one row count (lakes of a StepBatch, transitions of a sample)."""

    def __init__(self, state_tail: dict, rows: int):
        self.states = {
            name: tuple(_Field(f"{name}.{field}", dtype, (rows, *tail)) for field, (dtype, tail) in state_tail.items())
            for name in ("state", "next_state")
        }
        per_agent = (rows, *state_tail["active"][1])
        # StepBatch
        self.lakes, self.first = _Field("lakes", _I64, (rows,)), _Field("first", _BOOL, (rows,))
        self.actions, self.rewards = _Field("actions", _I8, per_agent), _Field("rewards", _F32, per_agent)
        self.terminated, self.valid = _Field("terminated", _BOOL, per_agent), _Field("valid", _BOOL, per_agent)
        # Sample
        self.index, self.generation = _Field("index", _I64, (rows,)), _Field("generation", _I64, (rows,))
        self.weight, self.agent = _Field("weight", _F32, (rows,)), _Field("agent", _I64, (rows,))
        self.action, self.reward = _Field("action", _I64, (rows,)), _Field("reward", _F32, (rows,))
        self.discount, self.version = _Field("discount", _F32, (rows,)), _Field("version", _I64, (rows,))
        # Priorities (and index, generation)
        self.priorities = _Field("priorities", _F64, (rows,))


class _Layout:
    """The bytes of a message of one row count as our encoders write it: constants around the arrays' data.

    After `head` (map header, version, kind), the top-level map holds the arrays in field order (a
    StepBatch's state in a nested map), each as `{"s": shape, "d": dtype, "b": data}`, then (a
    StepBatch's) worker, seq and version. Every array's data thus starts at an offset fixed by the
    row count, and so does each constant piece between them (keys, dtypes, shapes, bin headers).
    The compiled screen (`screen`, given `screen_table`) compares those pieces,
    and `views` gives the arrays in place, with no msgpack pass over the data; the bytes are what
    msgpack would write for the same map (tests pin that), so the generic decoder accepts them too.
    """

    __slots__ = ("fields", "consts", "end", "screen_table", "record", "arrays", "multibyte")

    def __init__(self, head: bytes, fields: tuple[_Field, ...], span_names: tuple[str, ...], walk, codec_spec: np.ndarray,
                 tail: bytes = b""):
        self.fields = fields
        self.consts: list[tuple[bytes, int]] = []
        """(piece, offset) of the constant bytes before each array's data."""
        holes, loose, piece, at, length = [], [], bytearray(head), 0, 0
        for spec in fields:
            key = spec.name.rsplit(".", 1)[-1]
            if spec.name == "state.idleness":
                piece += msgpack.packb("state") + b"\x85"
            piece += msgpack.packb(key) + b"\x83" + msgpack.packb("s") + msgpack.packb(spec.dims) + msgpack.packb("d")
            loose.append(length + len(piece) + 1)  # the dtype string's bytes, past its fixstr tag
            piece += msgpack.packb(spec.dtype_str) + msgpack.packb("b") + _bin_header(spec.nbytes)
            self.consts.append((bytes(piece), at))
            at += len(piece)
            length += len(piece)
            holes.append(at)
            at += spec.nbytes
            piece = bytearray()
        self.end = at
        """Where the arrays end (a StepBatch's worker, seq and version start)."""
        template = np.frombuffer(b"".join(const for const, _ in self.consts), dtype=_U8)
        mask = np.zeros(len(template), dtype=_U8)
        for start, spec in zip(loose, fields):
            assert bytes(template[start : start + len(spec.dtype_str)]) == spec.dtype_str.encode()
            mask[start : start + len(spec.dtype_str)] = 1
        starts = np.cumsum([0] + [len(const) for const, _ in self.consts])
        pieces = [(at, start, stop) for (_, at), start, stop in zip(self.consts, starts, starts[1:])]
        span = {f.name: (hole, hole + f.nbytes) for f, hole in zip(fields, holes)}
        message = b"".join(const + bytes(f.nbytes) for (const, _), f in zip(self.consts, fields)) + tail
        code, _, walked = walk(np.frombuffer(message, dtype=_U8), len(message))
        assert code == checks.OK, code
        spans = np.array([span[name] for name in span_names])
        self.screen_table = screen.pack_layout(codec_spec, self.end, np.array(pieces), spans, template, mask, walked)
        """For `screen`: the codec's `spec`, the pieces' offsets, the checked arrays' spans, the constant bytes and a
        mask of those that may differ in a message of this structure (dtype strings), and skim's walk of one."""
        names = [f"f{i}" for i in range(len(fields))]
        self.record = np.dtype({
            "names": names, "formats": [(f.dtype, f.shape) for f in fields], "offsets": holes, "itemsize": at,
        })
        """Every array of the message as a field of one record over its bytes: one view gives them all."""
        self.arrays = operator.itemgetter(*names)
        self.multibyte = tuple(i for i, f in enumerate(fields) if f.dtype.itemsize > 1)
        """The fields whose views may be unaligned."""

    def pieces(self, arrays) -> list | None:
        """The message up to its ints (if any), as pieces to join; None when an array's shape is not this layout's."""
        out = []
        for (const, _), spec, values in zip(self.consts, self.fields, arrays):
            array = _wire_array(spec.name, values, spec.dtype)
            if array.shape != spec.shape:
                return None
            out += (const, array.data if array.flags.c_contiguous else array.tobytes())
        return out

    def views(self, data: bytes) -> list[np.ndarray]:
        """The arrays of `data` (in this layout), read-only; an unaligned multi-byte one copied, as compiled code expects."""
        arrays = list(self.arrays(_ndarray((), self.record, data)))
        for i in self.multibyte:
            if not arrays[i].flags.aligned:  # no second signature of the compiled checks for unaligned views
                arrays[i] = arrays[i].copy()
                arrays[i].flags.writeable = False
        return arrays


class _StepLayout(_Layout):
    """A StepBatch's `_Layout`: its arrays in field order, the state's in a nested map, then worker, seq and version."""

    __slots__ = ()

    def __init__(self, spec: np.ndarray, *fields: _Field):
        super().__init__(_STEP_HEAD, fields, _SPANS, skim.walk, spec, _pack_ints(0, 0, 0))


class _PriorityLayout(_Layout):
    """A priority update's `_Layout`: index, generation and priorities, and nothing after them."""

    __slots__ = ()

    def __init__(self, spec: np.ndarray, *fields: _Field):
        super().__init__(_PRIORITY_HEAD, fields, tuple(f.name for f in fields), skim.walk_priorities, spec)


class _NoLayout:
    """What the screen gets in place of a layout for a message that does not start as a canonical one (end -1)."""

    __slots__ = ("screen_table",)
    end = -1

    def __init__(self, spec: np.ndarray):
        empty = np.zeros(0, dtype=np.int64)
        self.screen_table = screen.pack_layout(spec, -1, empty, empty, empty, empty, empty)


#: A StepBatch message's first bytes: a map of 12 entries, the schema version and the kind.
_STEP_HEAD = b"\x8c" + b"".join(msgpack.packb(x) for x in ("v", SCHEMA_VERSION, "k", "step_batch"))
#: Where the row count sits in a canonical StepBatch: in the first array's shape, [rows].
_ROWS_AT = len(_STEP_HEAD) + len(msgpack.packb("lakes") + b"\x83" + msgpack.packb("s")) + 1
#: A priority update's first bytes, and where its row count sits in the canonical layout.
_PRIORITY_HEAD = b"\x85" + b"".join(msgpack.packb(x) for x in ("v", SCHEMA_VERSION, "k", "priorities"))
_PRIORITY_ROWS_AT = len(_PRIORITY_HEAD) + len(msgpack.packb("index") + b"\x83" + msgpack.packb("s")) + 1
#: The arrays named by _canonical_priorities_fault's value codes (NON_FINITE aside).
_PRIORITY_VALUE_FAULTS = {checks.INDEX: "index", checks.NEGATIVE: "priorities", checks.GENERATION: "generation"}
#: The keys of the ints that end a canonical StepBatch.
_INT_KEYS = tuple(msgpack.packb(key) for key in ("worker", "seq", "version"))


_EMPTY_BIN = msgpack.packb(b"")


def _bin_header(nbytes: int) -> bytes:
    """msgpack's header of a bin of `nbytes` bytes."""
    return msgpack.packb(bytes(nbytes))[:-nbytes] if nbytes else _EMPTY_BIN


#: The layout fields whose bytes checks._canonical_step_fault reads, in its SPAN_* order.
_SPANS = ("lakes", "first", "state.positions", "state.active", "state.trail", "actions", "rewards", "terminated", "valid")
#: The bool arrays named by checks' *_BOOL codes.
_BOOL_FIELDS = {
    checks.ACTIVE_BOOL: "state.active", checks.FIRST_BOOL: "first", checks.TERMINATED_BOOL: "terminated",
    checks.VALID_BOOL: "valid",
}


def _cells_error(name: str, fault: int, height: int, width: int) -> DecodeError:
    """The DecodeError of a checks.cells_fault code for state `name`."""
    field_name = "positions" if fault == checks.POSITIONS else "trail"
    return DecodeError("value", f"{name}.{field_name}: cells off the {height}x{width} map")


def _bad_bools(name: str) -> DecodeError:
    return DecodeError("value", f"{name}: bool bytes other than 0 and 1")


def _non_finite(name: str) -> DecodeError:
    return DecodeError("non_finite", f"{name}: NaN or infinite values")


def _peek_rows(data: bytes, head: bytes = _STEP_HEAD, at: int = _ROWS_AT) -> int | None:
    """The row count of a canonical message (a StepBatch by default), read off its first array's shape; None where
    there is no such count.

    None also where the message does not start as one (another version or kind: refused sooner on the msgpack path).
    """
    if len(data) < at + 3 or data[at - 1] != 0x91 or not data.startswith(head):  # a list of one
        return None
    tag = data[at]
    if tag < 0x80:
        return tag
    if tag == 0xCC:
        return data[at + 1]
    if tag == 0xCD:
        return int.from_bytes(data[at + 1 : at + 3], "big")
    return None


def _pack_ints(worker: int, seq: int, version: int) -> bytes:
    """The end of a canonical StepBatch: its three ints with their keys."""
    key_worker, key_seq, key_version = _INT_KEYS
    return b"".join((key_worker, msgpack.packb(worker), key_seq, msgpack.packb(seq), key_version, msgpack.packb(version)))


def _take(value, field: _Field) -> np.ndarray:
    """`_array(value, field.name, field.dtype, field.shape)`, the expected map first.

    A map of exactly the keys b, d and s whose dtype string, shape (a list of ints) and byte length
    are the expected ones (bool bytes 0 or 1) is what `_array` accepts; anything else goes to it.
    """
    if type(value) is dict and len(value) == 3:
        try:
            data, dims, dtype_str = value["b"], value["s"], value["d"]
        except KeyError:
            pass
        else:
            if (
                type(data) is bytes and len(data) == field.nbytes and dtype_str == field.dtype_str
                and type(dims) is list and dims == field.dims
                # Entries equal to the expected ints are ints, equal floats (a float makes the sum one) or True
                # (== 1: only where 1 is expected); the sum is quicker than the types.
                and type(sum(dims)) is int and (field.no_ones or list(map(type, dims)) == field.types)
                and not (field.boolean and data.translate(None, _BOOL_BYTES))
            ):
                return _ndarray(field.shape, field.dtype, data)
    return _array(value, field.name, field.dtype, field.shape)


def _row_count(value, name: str, dtype: np.dtype, tail: tuple, max_rows: int) -> int:
    """The rows of array map `value` of shape (1..max_rows, *tail), read off its shape: `_take` checks the rest.

    Where its shape holds no such count, `_array` raises the reason.
    """
    if type(value) is dict and type(dims := value.get("s")) is list and dims and type(rows := dims[0]) is int:
        if 1 <= rows <= max_rows:
            return rows
    return len(_array(value, name, dtype, (None, *tail), max_rows))


def _pack(kind: str, **fields) -> bytes:
    """The message, packed by the thread's Packer: its buffer stays grown to the messages' size (up to a bound)."""
    try:
        packer = _packers.packer
    except AttributeError:
        packer = _packers.packer = msgpack.Packer(use_bin_type=True)
    data = packer.pack({"v": SCHEMA_VERSION, "k": kind, **fields})
    if len(data) > _PACKER_KEEPS_BYTES:
        del _packers.packer  # and its big buffer
    return data


_packers = threading.local()
#: Largest message after which a thread keeps its Packer (a fresh one grows its buffer by copies as it packs).
_PACKER_KEEPS_BYTES = 16 * 2**20


def _wire(name: str, values, dtype: np.dtype) -> dict:
    """The array map of `values` in the wire dtype; ValueError when integer or bool values do not fit it.

    Contiguous arrays travel as memoryviews: msgpack copies them once, into the message.
    """
    array = _wire_array(name, values, dtype)
    data = array.data
    return {"b": data if data.c_contiguous else array.tobytes(), "d": _DTYPE_STR[dtype], "s": list(array.shape)}


def _wire_array(name: str, values, dtype: np.dtype) -> np.ndarray:
    """`values` as an array of the wire dtype; ValueError when integer or bool values do not fit it."""
    array = values if type(values) is np.ndarray else np.asarray(values)
    if array.dtype != dtype:
        cast = array.astype(dtype)
        if dtype.kind != "f" and not np.array_equal(cast, array):
            raise ValueError(f"{name}: values do not fit {dtype}")
        array = cast
    return array


def _skimmed_fault(code: int, name: str | None, kind: str, keys: frozenset) -> DecodeError:
    """The DecodeError of a skim code of the structure (not a value) of a `kind` message, or (`name`) of one of its
    maps; either should hold exactly `keys`."""
    if code == skim.MALFORMED and name is None:
        return DecodeError("malformed", "not msgpack, cut short, over a length limit or with a key neither str nor bin")
    name = name or kind
    if code == skim.VERSION:
        return DecodeError("version", f"schema version: expected {SCHEMA_VERSION}")
    if code == skim.KIND:
        return DecodeError("kind", f"message kind: expected {kind!r}")
    if code == skim.KEYS:
        return DecodeError("keys", f"{name}: expected exactly the keys {sorted(keys)}")
    if code == skim.BOOL_VALUE:
        return _bad_bools(name)
    reason = {skim.DTYPE: "dtype", skim.SHAPE: "shape", skim.MALFORMED: "malformed"}[code]
    return DecodeError(reason, f"{name}: not a map of raw bytes of the expected dtype and shape")


def _returned(unpack, data: bytes):
    """`unpack(data)`, or the DecodeError it raises, returned without its traceback and the exception it was raised
    from: their frames would hold the receiver's stack (and its buffers) alive while the refusal is handed on."""
    try:
        return unpack(data)
    except DecodeError as error:
        error.__cause__ = error.__context__ = None
        return error.with_traceback(None)


def _unpack(data: bytes, kind: str, keys: frozenset, max_bytes: int) -> dict:
    """The top-level map of a `kind` message with exactly `keys`, after the size, version and kind checks."""
    error = _unparsed_fault(data, max_bytes)
    if error is not None:
        raise error
    return _parse(data, kind, keys, max_bytes)


def _unparsed_fault(data: bytes, max_bytes: int) -> DecodeError | None:
    """The refusal, before any parse, of a message over the size limit, not a map, or with a version or kind not ours."""
    if len(data) > max_bytes:
        return DecodeError("oversized", f"{len(data)} bytes > {max_bytes}")
    if not data or not _MAP_TAG[data[0]]:  # not a map: refused unparsed
        return DecodeError("malformed", _NOT_A_MAP[data[0]] if data else "expected a map, got first byte none")
    if len(data) > 3 and data.startswith(_VERSION_KEY, 1) and _NOT_THE_VERSION[data[3]]:
        # "v" first, as we write it, and what follows cannot be the version: refused unparsed (a deep nesting
        # there would cost the whole parse)
        return DecodeError("version", f"schema version: first byte 0x{data[3]:02x}, expected {SCHEMA_VERSION}")
    if len(data) > _KIND_AT and data.startswith(_VERSION_AND_KIND_KEY, 1) and not _STR_TAG[data[_KIND_AT]]:
        # the kind next, as we write it, and what follows is no string: refused unparsed too
        return DecodeError("kind", f"message kind: first byte 0x{data[_KIND_AT]:02x}, expected a string")
    return None


def _priorities_fault(code: int, which: int) -> DecodeError:
    """The DecodeError of a priority update's fault: a value code of checks, or (which: skim.PRIORITY_FIELDS) skim's."""
    if code in _PRIORITY_VALUE_FAULTS:
        return DecodeError("value", f"{_PRIORITY_VALUE_FAULTS[code]}: expected values >= 0")
    if code == checks.NON_FINITE:
        return _non_finite("priorities")
    name = skim.PRIORITY_FIELDS[which] if which >= 0 else None
    return _skimmed_fault(code, name, "priorities", _PRIORITY_KEYS if name is None else _ARRAY_KEYS)


def _parse(data: bytes, kind: str, keys: frozenset, max_bytes: int) -> dict:
    """`_unpack` past `_unparsed_fault`: the msgpack parse, then the version, kind and keys."""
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


#: How every message is unpacked (with a max_bin_len of its size limit).
_UNPACK_OPTIONS = dict(raw=False, strict_map_key=True, max_str_len=64, max_array_len=8, max_map_len=16, max_ext_len=0)
#: The key that our messages start with, packed.
_VERSION_KEY = msgpack.packb("v")
#: By first byte: the detail of a message refused as not a map.
_NOT_A_MAP = tuple(f"expected a map, got first byte {b:02x}" for b in range(256))
#: By first byte: whether a msgpack object starting with it cannot be SCHEMA_VERSION (its fixint, or an int tag).
_NOT_THE_VERSION = tuple(b != SCHEMA_VERSION and not 0xCC <= b <= 0xD3 for b in range(256))
#: The version entry and the kind's key, as our messages start after their map header; the kind's value follows.
_VERSION_AND_KIND_KEY = _VERSION_KEY + msgpack.packb(SCHEMA_VERSION) + msgpack.packb("k")
_KIND_AT = 1 + len(_VERSION_AND_KIND_KEY)
#: By first byte: whether a msgpack object starting with it is a map (fixmap, map 16, 32).
_MAP_TAG = tuple(0x80 <= b <= 0x8F or b in (0xDE, 0xDF) for b in range(256))
#: By first byte: whether a msgpack object starting with it is a string (fixstr, str 8, 16, 32).
_STR_TAG = tuple(0xA0 <= b <= 0xBF or 0xD9 <= b <= 0xDB for b in range(256))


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
        raise _bad_bools(name)
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _finite(array: np.ndarray, name: str) -> np.ndarray:
    if not checks.all_finite(array):
        raise _non_finite(name)
    return array


def _nonnegative(array: np.ndarray, name: str) -> np.ndarray:
    if not checks.within(array, 0, _INT64_MAX):
        raise DecodeError("value", f"{name}: expected values >= 0")
    return array


def _skim_spec(fields: _Rows) -> tuple:
    """(dtype strings, shapes, ranks, item sizes) of the arrays in skim.FIELDS order, from their maps at one row."""
    specs = [fields.lakes, fields.first, *fields.states["state"], fields.actions, fields.rewards, fields.terminated,
             fields.valid]
    assert [spec.name for spec in specs] == list(skim.FIELDS) and {len(spec.dtype_str) for spec in specs} == {3}
    dtypes = np.array([list(spec.dtype_str.encode()) for spec in specs], dtype=_U8)
    shapes = np.zeros((len(specs), 4), dtype=np.int64)
    for row, spec in enumerate(specs):
        shapes[row, : len(spec.shape)] = spec.shape
    ranks = np.array([len(spec.shape) for spec in specs], dtype=np.int64)
    return dtypes, shapes, ranks, np.array([spec.dtype.itemsize for spec in specs], dtype=np.int64)
