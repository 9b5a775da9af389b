"""The codec: bit-exact round trips, every refusal reason, read-only views, and fuzzing that only DecodeError escapes."""

from __future__ import annotations

import dataclasses
import doctest
import hashlib
import math
import threading
from concurrent.futures import ThreadPoolExecutor

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from distpatrol.transport import codec as codec_module
from distpatrol.transport.codec import (
    PRIORITY_HEADER,
    REASONS,
    SCHEMA_VERSION,
    STEP_HEADER,
    Codec,
    DecodeError,
    DropCounts,
    Limits,
    PriorityHeader,
    StepHeader,
)
from distpatrol.types import Sample, SampleInfo, StepBatch, StepState, WeightsMsg

N, H, W, T = 3, 9, 11, 4
LIMITS = Limits(n_agents=N, height=H, width=W, trail_length=T, max_lakes=8, max_sample=32, max_message_bytes=1 << 16)
CODEC = Codec(LIMITS)


def random_state(rng: np.random.Generator, rows: int) -> StepState:
    trail = np.stack([rng.integers(0, H, (rows, N, T)), rng.integers(0, W, (rows, N, T))], axis=-1).astype(np.int16)
    trail[:, :, :2] = -1  # no waypoint yet
    return StepState(
        idleness=rng.integers(0, 256, (rows, H, W), dtype=np.uint8),
        estimate=rng.integers(0, 256, (rows, H, W), dtype=np.uint8),
        positions=np.stack([rng.integers(0, H, (rows, N)), rng.integers(0, W, (rows, N))], axis=-1).astype(np.int16),
        active=rng.random((rows, N)) < 0.7,
        trail=trail,
    )


def random_batch(seed: int = 0, rows: int = 5) -> StepBatch:
    rng = np.random.default_rng(seed)
    return StepBatch(
        worker=3, seq=17, version=2**40, lakes=rng.permutation(LIMITS.max_lakes)[:rows],
        first=rng.random(rows) < 0.3, state=random_state(rng, rows),
        actions=rng.integers(-1, 8, (rows, N)).astype(np.int8), rewards=rng.standard_normal((rows, N), dtype=np.float32),
        terminated=rng.random((rows, N)) < 0.2, valid=rng.random((rows, N)) < 0.8,
    )


def random_sample(seed: int = 0, rows: int = 6) -> Sample:
    rng = np.random.default_rng(seed)
    return Sample(
        info=SampleInfo(
            index=rng.integers(0, 1000, rows), generation=rng.integers(0, 50, rows),
            weight=rng.random(rows, dtype=np.float32), q=rng.random(rows) + 0.5,
        ),
        state=random_state(rng, rows), next_state=random_state(rng, rows), agent=rng.integers(0, N, rows),
        action=rng.integers(0, 8, rows), reward=rng.standard_normal(rows, dtype=np.float32),
        discount=rng.random(rows, dtype=np.float32), version=rng.integers(0, 9, rows),
    )


def assert_same(a, b) -> None:
    """Dataclasses of arrays equal field by field, with the same dtypes and bytes."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            assert_same(x, y)
        elif isinstance(x, np.ndarray):
            assert y.dtype == x.dtype and y.shape == x.shape and y.tobytes() == x.tobytes(), f.name
        else:
            assert x == y, f.name


def reason(fn, data: bytes) -> str:
    with pytest.raises(DecodeError) as info:
        fn(data)
    assert info.value.reason in REASONS
    return info.value.reason


def edit(data: bytes, change) -> bytes:
    """The msgpack message with `change(msg)` applied to its unpacked map."""
    msg = msgpack.unpackb(data)
    change(msg)
    return msgpack.packb(msg)


def reheaded(frame: bytes, **changes) -> bytes:
    """A frame with fields of its header changed."""
    step = frame[4] == codec_module.STEP_BATCH  # the kind, after the 4-byte magic
    header, fields = (STEP_HEADER, StepHeader) if step else (PRIORITY_HEADER, PriorityHeader)
    values = fields._make(header.unpack_from(frame))._replace(**changes)
    return header.pack(*values) + frame[header.size :]


def span(name: str, rows: int) -> slice:
    """Where array `name` of a StepBatch frame of `rows` lakes lies."""
    at = STEP_HEADER.size
    for field, dtype, shape in CODEC._step_fields(rows):
        size = math.prod(shape) * dtype.itemsize
        if field == name:
            return slice(at, at + size)
        at += size
    raise KeyError(name)


def patched(frame: bytes, at: int, value: int) -> bytes:
    data = bytearray(frame)
    data[at] = value
    return bytes(data)


def _batch_with(**changes) -> bytes:
    return CODEC.encode_step_batch(dataclasses.replace(random_batch(), **changes))


def _state_with(**changes) -> StepState:
    return dataclasses.replace(random_batch().state, **changes)


# ---------------------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("rows", [1, 2, 5, 8])
def test_step_batch_round_trip_is_bit_exact(rows):
    batch = random_batch(seed=rows, rows=rows)
    assert_same(batch, CODEC.decode_step_batch(CODEC.encode_step_batch(batch)))


def test_decoded_arrays_are_aligned_read_only_views_of_the_received_bytes():
    data = CODEC.encode_step_batch(random_batch())
    decoded = CODEC.decode_step_batch(data)
    arrays = [decoded.lakes, decoded.first, decoded.actions, decoded.rewards, decoded.terminated, decoded.valid,
              *(getattr(decoded.state, f.name) for f in dataclasses.fields(decoded.state))]
    for array in arrays:
        assert array.flags.aligned and not array.flags.writeable and np.shares_memory(array, np.frombuffer(data, np.uint8))
        with pytest.raises(ValueError):
            array.flags.writeable = True  # never writable: the bytes are immutable
    with pytest.raises(ValueError):
        decoded.rewards[0, 0] = 1.0


@pytest.mark.parametrize("wrap", [bytearray, memoryview])
def test_decoded_arrays_do_not_alias_a_mutable_input_buffer(wrap):
    buffer = bytearray(CODEC.encode_step_batch(random_batch()))
    decoded = CODEC.decode_step_batch(wrap(buffer))
    before = decoded.state.idleness.copy()
    buffer[STEP_HEADER.size :] = bytes(len(buffer) - STEP_HEADER.size)
    assert np.array_equal(decoded.state.idleness, before)


def test_encoder_converts_compatible_dtypes_and_refuses_values_that_do_not_fit():
    batch = random_batch()
    wide = dataclasses.replace(batch, lakes=batch.lakes.astype(np.int32), actions=batch.actions.astype(np.int64),
                               rewards=batch.rewards.astype(np.float64))
    assert_same(batch, CODEC.decode_step_batch(CODEC.encode_step_batch(wide)))
    with pytest.raises(ValueError, match="actions"):
        CODEC.encode_step_batch(dataclasses.replace(batch, actions=batch.actions.astype(np.int64) + 300))


def test_encoder_refuses_arrays_of_other_shapes_than_the_runs():
    batch = random_batch()
    with pytest.raises(ValueError, match="actions"):
        CODEC.encode_step_batch(dataclasses.replace(batch, actions=np.zeros((5, N + 1), np.int8)))
    with pytest.raises(ValueError, match="idleness"):
        CODEC.encode_step_batch(dataclasses.replace(batch, state=_state_with(idleness=np.zeros((5, W, H), np.uint8))))
    with pytest.raises(ValueError, match="generation"):
        CODEC.encode_priorities(np.arange(4), np.arange(3), np.ones(4))


def test_encoder_takes_non_contiguous_arrays():
    batch = random_batch()
    strided = dataclasses.replace(
        batch, rewards=np.asfortranarray(batch.rewards),
        state=dataclasses.replace(batch.state, idleness=np.asfortranarray(batch.state.idleness),
                                  trail=batch.state.trail.copy(order="F")),
    )
    assert CODEC.encode_step_batch(strided) == CODEC.encode_step_batch(batch)


@pytest.mark.parametrize("worker, seq, version", [(0, 0, 0), (127, 128, 2**16), (2**32, 2**40, 2**63 - 1)])
def test_header_ints_of_every_size_round_trip(worker, seq, version):
    batch = dataclasses.replace(random_batch(), worker=worker, seq=seq, version=version)
    assert_same(batch, CODEC.decode_step_batch(CODEC.encode_step_batch(batch)))


@pytest.mark.parametrize("field, value", [("worker", 2**63), ("seq", -(2**63) - 1), ("version", 2**64 - 1)])
def test_header_ints_past_int64_are_refused_by_the_encoder(field, value):
    with pytest.raises(ValueError, match="header"):
        CODEC.encode_step_batch(dataclasses.replace(random_batch(), **{field: value}))


def test_sample_request_round_trip():
    request = CODEC.decode_sample_request(CODEC.encode_sample_request(32, 0.4, request_id=9))
    assert (request.batch_size, request.beta, request.request_id) == (32, 0.4, 9)


def test_sample_round_trip_and_not_ready():
    sample = random_sample()
    request_id, decoded = CODEC.decode_sample(CODEC.encode_sample(sample, request_id=5))
    assert request_id == 5
    assert_same(sample, decoded)
    assert CODEC.decode_sample(CODEC.encode_sample(None, request_id=6)) == (6, None)


@pytest.mark.parametrize("rows", [1, 7, 32])
def test_priorities_round_trip(rows):
    rng = np.random.default_rng(rows)
    index, generation, priorities = rng.integers(0, 100, rows), rng.integers(0, 5, rows), rng.random(rows)
    decoded = CODEC.decode_priorities(CODEC.encode_priorities(index, generation, priorities))
    assert decoded.index.tolist() == index.tolist() and decoded.generation.tolist() == generation.tolist()
    assert decoded.priorities.tobytes() == priorities.tobytes()
    assert not any(a.flags.writeable for a in (decoded.index, decoded.generation, decoded.priorities))


def test_credits_round_trip():
    credits = CODEC.decode_credits(CODEC.encode_credits(48, np.array([0, 7, 2**40])))
    assert credits.share == 48 and credits.next_seq.tolist() == [0, 7, 2**40] and not credits.next_seq.flags.writeable


def test_weights_round_trip():
    msg = WeightsMsg(version=12, blob=bytes(range(256)) * 10)
    assert CODEC.decode_weights(CODEC.encode_weights(msg, "vae")) == ("vae", msg)


def test_weights_may_exceed_the_message_limit_up_to_their_own():
    blob = bytes(LIMITS.max_message_bytes + 10)
    assert CODEC.decode_weights(CODEC.encode_weights(WeightsMsg(1, blob), "qnet"))[1].blob == blob
    small = Codec(dataclasses.replace(LIMITS, max_weights_bytes=100))
    assert reason(small.decode_weights, CODEC.encode_weights(WeightsMsg(1, bytes(101)), "qnet")) == "oversized"


def test_docstrings():
    assert doctest.testmod(codec_module).failed == 0


# ---------------------------------------------------------------------------------------------- frame refusals
@pytest.mark.parametrize("decode", [CODEC.decode_step_batch, CODEC.decode_priorities])
def test_what_is_not_a_frame_is_malformed_or_oversized(decode):
    assert reason(decode, b"") == "malformed"
    assert reason(decode, b"\xc1garbage") == "malformed"
    assert reason(decode, b"DPF") == "malformed"  # shorter than the magic, kind and version
    assert reason(decode, CODEC.encode_sample_request(4, 0.5, 1)) == "malformed"  # msgpack: no magic
    assert reason(decode, bytes(LIMITS.max_message_bytes + 1)) == "oversized"


@pytest.mark.parametrize("kind", ["step_batch", "priorities"])
def test_a_frame_is_refused_at_every_length_but_its_own(kind):
    data = CODEC.encode_step_batch(random_batch(rows=1)) if kind == "step_batch" else CODEC.encode_priorities(
        np.arange(2), np.arange(2), np.ones(2))
    decode = CODEC.decode_step_batch if kind == "step_batch" else CODEC.decode_priorities
    for cut in range(len(data)):
        assert reason(decode, data[:cut]) == "malformed", cut
    for extra in (b"\x00", bytes(8), data):
        assert reason(decode, data + extra) == "malformed"
    decode(data)


def test_version_and_kind_are_read_off_the_header():
    step = CODEC.encode_step_batch(random_batch())
    priorities = CODEC.encode_priorities(np.arange(3), np.arange(3), np.ones(3))
    for schema in (0, SCHEMA_VERSION - 1, SCHEMA_VERSION + 1, 2**16 - 1):
        assert reason(CODEC.decode_step_batch, reheaded(step, schema=schema)) == "version"
        assert reason(CODEC.decode_priorities, reheaded(priorities, schema=schema)) == "version"
    assert reason(CODEC.decode_step_batch, priorities) == "kind"
    assert reason(CODEC.decode_priorities, step) == "kind"
    assert reason(CODEC.decode_step_batch, reheaded(step, kind=9)) == "kind"
    assert reason(CODEC.decode_step_batch, reheaded(step, magic=b"DPFX")) == "malformed"


@pytest.mark.parametrize("field, value", [
    ("n_agents", N + 1), ("height", W), ("width", H), ("trail_length", T - 1), ("rows", 0),
    ("rows", LIMITS.max_lakes + 1), ("rows", 2**63 - 1), ("rows", -1),
])
def test_a_header_of_another_run_or_row_count_is_refused_as_shape(field, value):
    assert reason(CODEC.decode_step_batch, reheaded(CODEC.encode_step_batch(random_batch()), **{field: value})) == "shape"


def test_a_frame_of_another_map_size_is_refused_as_shape():
    other = Codec(dataclasses.replace(LIMITS, height=W, width=H))  # the same number of cells, transposed
    batch = dataclasses.replace(random_batch(), state=_state_with(idleness=np.zeros((5, W, H), np.uint8),
                                                                  estimate=np.zeros((5, W, H), np.uint8)))
    assert reason(CODEC.decode_step_batch, other.encode_step_batch(batch)) == "shape"


@pytest.mark.parametrize("field", ["worker", "seq", "version"])
def test_negative_header_ints_are_refused_as_value(field):
    assert reason(CODEC.decode_step_batch, reheaded(CODEC.encode_step_batch(random_batch()), **{field: -1})) == "value"


@pytest.mark.parametrize("name", ["first", "active", "terminated", "valid"])
@pytest.mark.parametrize("byte", [2, 0xFF])
def test_bool_bytes_other_than_0_and_1_are_refused(name, byte):
    data = CODEC.encode_step_batch(random_batch())
    with pytest.raises(DecodeError, match=f"^value: {name}"):
        CODEC.decode_step_batch(patched(data, span(name, 5).stop - 1, byte))


def test_step_batch_value_rejections():
    batch = random_batch()
    rewards = batch.rewards.copy()
    for bad in (np.nan, np.inf, -np.inf):
        rewards[1, 2] = bad
        assert reason(CODEC.decode_step_batch, _batch_with(rewards=rewards)) == "non_finite"
    for bad in (8, -2, 127, -128):
        actions = batch.actions.copy()
        actions[0, 0] = bad
        assert reason(CODEC.decode_step_batch, _batch_with(actions=actions)) == "value"
    for lakes in ([0, 0, 1, 2, 3], [0, 1, 2, 3, LIMITS.max_lakes], [-1, 0, 1, 2, 3], [0, 1, 2, 3, 2**62]):
        assert reason(CODEC.decode_step_batch, _batch_with(lakes=np.array(lakes))) == "value"
    for row, col in ((H, 0), (0, W), (-1, 0), (-1, -1), (-32768, 0)):
        positions = batch.state.positions.copy()
        positions[2, 1] = (row, col)
        assert reason(CODEC.decode_step_batch, _batch_with(state=_state_with(positions=positions))) == "value"
    for cell in ((-1, 3), (H, W), (-2, -2), (0, -1)):
        trail = batch.state.trail.copy()
        trail[0, 0, 3] = cell
        assert reason(CODEC.decode_step_batch, _batch_with(state=_state_with(trail=trail))) == "value"


def test_values_at_the_edges_of_their_ranges_are_taken():
    batch = random_batch(rows=3)
    positions = batch.state.positions.copy()
    positions[0, 0], positions[1, 0] = (H - 1, W - 1), (0, 0)
    trail = batch.state.trail.copy()
    trail[0, 0, 0], trail[0, 1, 0] = (-1, -1), (H - 1, W - 1)
    rewards = batch.rewards.copy()
    rewards[0, :2] = np.finfo(np.float32).max, -np.finfo(np.float32).max  # finite, whatever their sum
    edges = dataclasses.replace(
        batch, lakes=np.array([0, LIMITS.max_lakes - 1, 3]), actions=np.tile(np.int8([-1, 7, 0]), (3, 1)),
        rewards=rewards, state=dataclasses.replace(batch.state, positions=positions, trail=trail),
    )
    assert_same(edges, CODEC.decode_step_batch(CODEC.encode_step_batch(edges)))
    largest = random_batch(rows=LIMITS.max_lakes)
    assert len(CODEC.decode_step_batch(CODEC.encode_step_batch(largest)).lakes) == LIMITS.max_lakes


def _reference_cells_ok(positions: np.ndarray, trail: np.ndarray) -> tuple[bool, bool]:
    """The cell rules as plain comparisons: positions on the map; trail entries on it or (-1, -1)."""
    def on_map(cells):
        return (cells[..., 0] >= 0) & (cells[..., 0] < H) & (cells[..., 1] >= 0) & (cells[..., 1] < W)
    none = (trail[..., 0] == -1) & (trail[..., 1] == -1)
    return bool(on_map(positions).all()), bool((on_map(trail) | none).all())


_CELLS = st.tuples(st.integers(-32768, 32767), st.integers(-32768, 32767))


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1), spread=st.integers(0, 3),
    position=st.none() | _CELLS | st.tuples(st.integers(-2, H), st.integers(-2, W)),
    entry=st.none() | _CELLS | st.tuples(st.integers(-2, H), st.integers(-2, W)),
)
def test_cells_are_checked_as_the_reference_rules_say(seed, spread, position, entry):
    """Cells on the map (or `spread` off it), with one position and one trail entry set to any cell."""
    rng = np.random.default_rng(seed)
    positions = np.stack([rng.integers(-spread, H + spread, (2, N)), rng.integers(-spread, W + spread, (2, N))], -1)
    trail = np.stack([rng.integers(-spread, H + spread, (2, N, T)), rng.integers(-spread, W + spread, (2, N, T))], -1)
    trail[rng.random((2, N, T)) < 0.4] = -1
    if position is not None:
        positions[rng.integers(2), rng.integers(N)] = position
    if entry is not None:
        trail[rng.integers(2), rng.integers(N), rng.integers(T)] = entry
    positions, trail = positions.astype(np.int16), trail.astype(np.int16)
    batch = random_batch(rows=2)
    data = CODEC.encode_step_batch(dataclasses.replace(
        batch, state=dataclasses.replace(batch.state, positions=positions, trail=trail)))
    positions_ok, trail_ok = _reference_cells_ok(positions, trail)
    if positions_ok and trail_ok:
        decoded = CODEC.decode_step_batch(data)
        assert decoded.state.positions.tobytes() == positions.tobytes()
        assert decoded.state.trail.tobytes() == trail.tobytes()
    else:
        with pytest.raises(DecodeError, match="positions" if not positions_ok else "trail") as info:
            CODEC.decode_step_batch(data)
        assert info.value.reason == "value"


@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.integers(-(2**63), 2**63 - 1) | st.integers(0, 20), min_size=1, max_size=8))
@example(values=list(range(8)))
@example(values=[7, 6, 5, 4, 3, 2, 1, 7])
def test_lakes_are_taken_exactly_when_distinct_and_in_range(values):
    rows = len(values)
    lakes = np.array(values, dtype=np.int64)
    data = CODEC.encode_step_batch(dataclasses.replace(random_batch(rows=rows), lakes=lakes))
    if len(set(values)) == rows and min(values) >= 0 and max(values) < LIMITS.max_lakes:
        assert CODEC.decode_step_batch(data).lakes.tolist() == values
    else:
        assert reason(CODEC.decode_step_batch, data) == "value"


# ---------------------------------------------------------------------------------------------- priority refusals
@pytest.mark.parametrize(("field", "value", "expected"), [
    ("index", -1, "value"), ("generation", -5, "value"), ("priorities", -0.5, "value"), ("priorities", np.nan, "non_finite"),
    ("priorities", -np.inf, "non_finite"), ("priorities", np.inf, "non_finite"), ("priorities", -0.0, None),
])
def test_priority_values(field, value, expected):
    arrays = {"index": np.arange(4), "generation": np.zeros(4, np.int64), "priorities": np.ones(4)}
    arrays[field] = arrays[field].astype(np.float64 if field == "priorities" else np.int64)
    arrays[field][2] = value
    data = CODEC.encode_priorities(arrays["index"], arrays["generation"], arrays["priorities"])
    if expected is None:
        assert CODEC.decode_priorities(data).priorities[2] == 0.0
    else:
        assert reason(CODEC.decode_priorities, data) == expected


def test_priority_row_counts():
    assert reason(CODEC.decode_priorities, CODEC.encode_priorities(np.arange(0), np.arange(0), np.ones(0))) == "shape"
    many = np.arange(LIMITS.max_sample + 1)
    assert reason(CODEC.decode_priorities, CODEC.encode_priorities(many, many, np.ones(len(many)))) == "shape"
    data = CODEC.encode_priorities(np.arange(4), np.arange(4), np.ones(4))
    assert reason(CODEC.decode_priorities, reheaded(data, rows=3)) == "malformed"  # the arrays of 4 rows left


# ---------------------------------------------------------------------------------------------- msgpack refusals
def test_msgpack_messages_garbage_version_kind_and_keys():
    data = CODEC.encode_sample(random_sample(), 1)
    assert reason(CODEC.decode_sample, b"\xc1garbage") == "malformed"
    assert reason(CODEC.decode_sample, data[: len(data) // 2]) == "malformed"
    assert reason(CODEC.decode_sample, data + b"\x00") == "malformed"
    assert reason(CODEC.decode_sample, msgpack.packb([1, 2, 3])) == "malformed"
    assert reason(CODEC.decode_sample, b"\x91" * 5000 + b"\x00") == "malformed"  # past msgpack's nesting limit
    assert reason(CODEC.decode_sample, CODEC.encode_step_batch(random_batch())) == "malformed"  # a frame
    assert reason(CODEC.decode_sample, bytes(LIMITS.max_message_bytes + 1)) == "oversized"
    assert reason(CODEC.decode_sample, edit(data, lambda m: m.update(v=SCHEMA_VERSION + 1))) == "version"
    assert reason(CODEC.decode_sample, edit(data, lambda m: m.update(v=True))) == "version"
    assert reason(CODEC.decode_sample, edit(data, lambda m: m.pop("v"))) == "version"
    assert reason(CODEC.decode_sample, CODEC.encode_sample_request(4, 0.5, 1)) == "kind"
    assert reason(CODEC.decode_sample, edit(data, lambda m: m.update(extra=1))) == "keys"
    assert reason(CODEC.decode_sample, edit(data, lambda m: m["sample"].pop("reward"))) == "keys"
    assert reason(CODEC.decode_sample, edit(data, lambda m: m["sample"]["state"].pop("trail"))) == "keys"
    assert reason(CODEC.decode_sample, edit(data, lambda m: m["sample"]["index"].update(x=0))) == "keys"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda m: m["reward"].update(d="<f8"), "dtype"),
        (lambda m: m["state"]["positions"].update(d="<i4"), "dtype"),
        (lambda m: m["action"].update(s=[7]), "shape"),
        (lambda m: m["index"].update(s=[0], b=b""), "shape"),
        (lambda m: m["index"].update(s=[1.0]), "shape"),
        (lambda m: m["state"]["trail"].update(s=[6, N, T, 3]), "shape"),
        (lambda m: m["state"]["idleness"].update(b=m["state"]["idleness"]["b"][:-1]), "shape"),
        (lambda m: m["state"]["active"].update(b=b"\x02" + m["state"]["active"]["b"][1:]), "value"),
        (lambda m: m["state"]["active"].update(b=m["state"]["active"]["b"].decode("latin-1")), "malformed"),
        (lambda m: m.update(state=[1]), "malformed"),
    ],
)
def test_sample_field_rejections(change, expected):
    data = edit(CODEC.encode_sample(random_sample(), 1), lambda m: change(m["sample"]))
    assert reason(CODEC.decode_sample, data) == expected


def test_sample_value_rejections():
    sample = random_sample()
    for name, bad, expected in (("agent", N, "value"), ("agent", -1, "value"), ("action", 8, "value"),
                                ("action", -1, "value"), ("version", -(2**63), "value"), ("reward", np.nan, "non_finite"),
                                ("discount", np.inf, "non_finite")):
        values = getattr(sample, name).copy()
        values[1] = bad
        assert reason(CODEC.decode_sample, CODEC.encode_sample(dataclasses.replace(sample, **{name: values}), 1)) == expected
    for name, bad, expected in (("weight", np.nan, "non_finite"), ("index", -1, "value"), ("generation", -1, "value")):
        values = getattr(sample.info, name).copy()
        values[0] = bad
        info = dataclasses.replace(sample.info, **{name: values})
        assert reason(CODEC.decode_sample, CODEC.encode_sample(dataclasses.replace(sample, info=info), 1)) == expected
    positions = sample.next_state.positions.copy()
    positions[0, 0] = (H, 0)
    off_map = dataclasses.replace(sample, next_state=dataclasses.replace(sample.next_state, positions=positions))
    assert reason(CODEC.decode_sample, CODEC.encode_sample(off_map, 1)) == "value"
    short = dataclasses.replace(sample, next_state=random_sample(rows=5).next_state)
    assert reason(CODEC.decode_sample, CODEC.encode_sample(short, 1)) == "shape"
    big = random_sample(rows=LIMITS.max_sample + 1)
    assert reason(Codec(dataclasses.replace(LIMITS, max_message_bytes=1 << 20)).decode_sample,
                  CODEC.encode_sample(big, 1)) == "shape"


def test_sample_request_rejections():
    data = CODEC.encode_sample_request(8, 0.5, 1)
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(0, 0.5, 1)) == "value"
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(LIMITS.max_sample + 1, 0.5, 1)) == "value"
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(8, 1.5, 1)) == "value"
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(8, float("nan"), 1)) == "value"
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(8, 0.5, -1)) == "value"
    assert reason(CODEC.decode_sample_request, edit(data, lambda m: m.update(beta=1))) == "value"


def test_credits_rejections():
    data = CODEC.encode_credits(5, np.arange(3))
    assert reason(CODEC.decode_credits, edit(data, lambda m: m.update(share=-1))) == "value"
    assert reason(CODEC.decode_credits, edit(data, lambda m: m.update(share=2.5))) == "value"
    assert reason(CODEC.decode_credits, CODEC.encode_credits(5, np.array([1, -1]))) == "value"
    assert reason(CODEC.decode_credits, CODEC.encode_credits(5, np.arange(0))) == "shape"
    many = Codec(dataclasses.replace(LIMITS, max_workers=2))
    assert reason(many.decode_credits, data) == "shape"
    assert reason(CODEC.decode_credits, edit(data, lambda m: m.update(extra=1))) == "keys"
    assert reason(CODEC.decode_credits, CODEC.encode_sample_request(4, 0.5, 1)) == "kind"


def test_weights_rejections():
    data = CODEC.encode_weights(WeightsMsg(version=3, blob=b"abcdef"), "qnet")
    assert reason(CODEC.decode_weights, edit(data, lambda m: m.update(blob=b"abcdeg"))) == "checksum"
    assert reason(CODEC.decode_weights, edit(data, lambda m: m.update(sha256=hashlib.sha256(b"x").digest()[:31]))) == "malformed"
    assert reason(CODEC.decode_weights, edit(data, lambda m: m.update(net="policy"))) == "value"
    assert reason(CODEC.decode_weights, edit(data, lambda m: m.update(version=-3))) == "value"


def test_limits_are_validated():
    with pytest.raises(ValueError, match="n_agents"):
        Limits(n_agents=0, height=H, width=W, trail_length=T)
    with pytest.raises(ValueError, match="int16"):
        Limits(n_agents=N, height=40_000, width=W, trail_length=T)


def test_decode_errors_name_their_reason_and_detail():
    error = DecodeError("shape", "lakes: 0 rows")
    assert (error.reason, error.detail, str(error)) == ("shape", "lakes: 0 rows", "shape: lakes: 0 rows")


def test_drop_counts():
    drops = DropCounts()
    for r in ("malformed", "malformed", "oversized"):
        drops.add(r)
    assert drops.counts == {"malformed": 2, "oversized": 1} and drops.total == 3


def test_drop_counts_of_threads_at_once_are_all_kept():
    drops = DropCounts()

    def count(reason):
        for _ in range(20_000):
            drops.add(reason)

    threads = [threading.Thread(target=count, args=(reason,)) for reason in ("a", "b", "a", "b")]
    for thread in threads:
        thread.start()
    seen = [drops.total for _ in range(50)]  # read while they count
    for thread in threads:
        thread.join()
    assert drops.counts == {"a": 40_000, "b": 40_000} and seen == sorted(seen)


def test_threads_encode_and_decode_at_once():
    batches = [random_batch(seed, rows=1 + seed % LIMITS.max_lakes) for seed in range(16)]
    expected = [CODEC.encode_step_batch(batch) for batch in batches]

    def round_trip(i):
        data = CODEC.encode_step_batch(batches[i])
        assert_same(batches[i], CODEC.decode_step_batch(data))
        return data

    with ThreadPoolExecutor(4) as pool:
        for _ in range(5):
            assert list(pool.map(round_trip, range(len(batches)))) == expected


# ---------------------------------------------------------------------------------------------- fuzzing
DECODERS = (CODEC.decode_step_batch, CODEC.decode_sample_request, CODEC.decode_sample, CODEC.decode_priorities,
            CODEC.decode_weights, CODEC.decode_credits)
VALID = (
    CODEC.encode_step_batch(random_batch(rows=2)), CODEC.encode_sample_request(4, 0.3, 2),
    CODEC.encode_sample(random_sample(rows=2), 3), CODEC.encode_priorities(np.arange(3), np.arange(3), np.ones(3)),
    CODEC.encode_weights(WeightsMsg(1, b"w" * 40), "qnet"), CODEC.encode_credits(9, np.arange(3)),
)


def _decode_or_reject(decoder, data: bytes) -> None:
    try:
        decoder(data)
    except DecodeError as error:
        assert error.reason in REASONS


def mutate(message: bytes, edits, cut, targets: range | None = None) -> bytes:
    """`message` with each (position, value, op) edit applied, at `targets[position]` when given, then cut."""
    data = bytearray(message)
    for position, value, op in edits:
        i = targets[position % len(targets)] if targets else position % (len(data) + 1)
        if op == "insert":
            data.insert(i, value)
        elif i < len(data):
            if op == "set":
                data[i] = value
            else:
                del data[i]
    if cut is not None:
        data = data[: cut % (len(data) + 1)]
    return bytes(data)


_EDITS = st.lists(st.tuples(st.integers(0, 2**20), st.integers(0, 255), st.sampled_from(["set", "insert", "delete"])),
                  min_size=1, max_size=6)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=512), which=st.integers(0, len(DECODERS) - 1))
def test_random_bytes_decode_or_raise_decode_error(data, which):
    _decode_or_reject(DECODERS[which], data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(which=st.integers(0, len(VALID) - 1), edits=_EDITS, cut=st.one_of(st.none(), st.integers(0, 2**20)))
def test_mutated_messages_decode_or_raise_decode_error(which, edits, cut):
    data = mutate(VALID[which], edits, cut)
    for decoder in DECODERS:
        _decode_or_reject(decoder, data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(edits=_EDITS, in_header=st.booleans(), kind=st.sampled_from([0, 3]))
def test_frames_with_edited_bytes_are_refused_or_decode_to_what_the_bytes_say(edits, in_header, kind):
    """An edit in place keeps the length: such a frame decodes exactly when its header and values pass the checks."""
    size = STEP_HEADER.size if kind == 0 else PRIORITY_HEADER.size
    data = mutate(VALID[kind], [(p, v, "set") for p, v, _ in edits], None, range(size) if in_header else None)
    _decode_or_reject(DECODERS[kind], data)


@settings(max_examples=200, deadline=None)
@given(value=st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8) | st.binary(max_size=16),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=4), children, max_size=4),
    max_leaves=12,
), field=st.sampled_from(["index", "state", "reward", "agent"]))
def test_well_formed_msgpack_with_wrong_values_raises_decode_error(value, field):
    data = edit(VALID[2], lambda m: m["sample"].update({field: value}))
    _decode_or_reject(CODEC.decode_sample, data)
