"""The msgpack codec: bit-exact round trips, one rejection per reason, and fuzzing that only DecodeError escapes."""

from __future__ import annotations

import dataclasses
import doctest
import hashlib
import json
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import msgpack
import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from distpatrol.transport import checks, screen, skim
from distpatrol.transport import codec as codec_module
from distpatrol.transport.codec import REASONS, SCHEMA_VERSION, Codec, DecodeError, DropCounts, Limits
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
            weight=rng.random(rows, dtype=np.float32),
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


def refusal(read, data: bytes) -> str:
    """The reason of the DecodeError that `read` (a reader that returns its refusals) returns for `data`."""
    result = read(data)
    assert isinstance(result, DecodeError), f"not refused: {result!r}"
    assert result.reason in REASONS
    return result.reason


def edit(data: bytes, change) -> bytes:
    """The message with `change(msg)` applied to its unpacked map."""
    msg = msgpack.unpackb(data)
    change(msg)
    return msgpack.packb(msg)


# ---------------------------------------------------------------------------------------------- round trips
def test_step_batch_round_trip_is_bit_exact_and_read_only():
    batch = random_batch()
    decoded = CODEC.decode_step_batch(CODEC.encode_step_batch(batch))
    assert_same(batch, decoded)
    assert not decoded.state.idleness.flags.writeable
    with pytest.raises(ValueError):
        decoded.rewards[0, 0] = 1.0


def test_decoded_arrays_do_not_alias_the_input_buffer():
    buffer = bytearray(CODEC.encode_step_batch(random_batch()))
    decoded = CODEC.decode_step_batch(buffer)
    before = decoded.state.idleness.copy()
    buffer[:] = bytes(len(buffer))
    assert np.array_equal(decoded.state.idleness, before)


def test_encoder_converts_compatible_dtypes_and_refuses_values_that_do_not_fit():
    batch = random_batch()
    wide = dataclasses.replace(batch, lakes=batch.lakes.astype(np.int32), actions=batch.actions.astype(np.int64),
                               rewards=batch.rewards.astype(np.float64))
    assert_same(batch, CODEC.decode_step_batch(CODEC.encode_step_batch(wide)))
    with pytest.raises(ValueError, match="actions"):
        CODEC.encode_step_batch(dataclasses.replace(batch, actions=batch.actions.astype(np.int64) + 300))


def test_sample_request_round_trip():
    request = CODEC.decode_sample_request(CODEC.encode_sample_request(32, 0.4, request_id=9))
    assert (request.batch_size, request.beta, request.request_id) == (32, 0.4, 9)


def test_sample_round_trip_and_not_ready():
    sample = random_sample()
    request_id, decoded = CODEC.decode_sample(CODEC.encode_sample(sample, request_id=5))
    assert request_id == 5
    assert_same(sample, decoded)
    assert CODEC.decode_sample(CODEC.encode_sample(None, request_id=6)) == (6, None)


def test_priorities_round_trip():
    rng = np.random.default_rng(1)
    index, generation, priorities = rng.integers(0, 100, 7), rng.integers(0, 5, 7), rng.random(7)
    decoded = CODEC.decode_priorities(CODEC.encode_priorities(index, generation, priorities))
    assert decoded.index.tolist() == index.tolist() and decoded.generation.tolist() == generation.tolist()
    assert decoded.priorities.tobytes() == priorities.tobytes()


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


# ---------------------------------------------------------------------------------------------- rejections
def test_garbage_truncated_and_oversized_messages():
    data = CODEC.encode_step_batch(random_batch())
    assert reason(CODEC.decode_step_batch, b"\xc1garbage") == "malformed"
    assert reason(CODEC.decode_step_batch, data[: len(data) // 2]) == "malformed"
    assert reason(CODEC.decode_step_batch, data + b"\x00") == "malformed"
    assert reason(CODEC.decode_step_batch, bytes(LIMITS.max_message_bytes + 1)) == "oversized"
    assert reason(CODEC.decode_step_batch, msgpack.packb([1, 2, 3])) == "malformed"


def test_version_kind_and_keys():
    data = CODEC.encode_step_batch(random_batch())
    assert reason(CODEC.decode_step_batch, edit(data, lambda m: m.update(v=SCHEMA_VERSION + 1))) == "version"
    assert reason(CODEC.decode_step_batch, edit(data, lambda m: m.update(v=True))) == "version"
    assert reason(CODEC.decode_step_batch, edit(data, lambda m: m.pop("v"))) == "version"
    assert reason(CODEC.decode_sample, data) == "kind"
    assert reason(CODEC.decode_step_batch, edit(data, lambda m: m.pop("rewards"))) == "keys"
    assert reason(CODEC.decode_step_batch, edit(data, lambda m: m.update(extra=1))) == "keys"
    assert reason(CODEC.decode_step_batch, edit(data, lambda m: m["state"].pop("trail"))) == "keys"
    assert reason(CODEC.decode_step_batch, edit(data, lambda m: m["lakes"].update(x=0))) == "keys"


def test_a_version_or_kind_that_cannot_be_ours_is_refused_before_msgpack_reads_what_follows():
    nesting = b"\x91" * 5000 + b"\x00"  # past msgpack's nesting limit: a parse would fail on it, at length
    assert reason(CODEC.decode_step_batch, b"\x82\xa1v" + nesting) == "version"
    assert reason(CODEC.decode_step_batch, b"\x82\xa1v\x01\xa1k" + nesting) == "kind"
    assert reason(CODEC.decode_priorities, b"\x82\xa1v\x01\xa1k" + nesting) == "kind"
    # a kind that is a string goes on to msgpack, however it is encoded
    data = CODEC.encode_step_batch(random_batch())
    as_str8 = data.replace(b"\xaastep_batch", b"\xd9\x0astep_batch", 1)
    assert as_str8 != data and CODEC.decode_step_batch(as_str8).seq == CODEC.decode_step_batch(data).seq
    assert reason(CODEC.decode_step_batch, b"\x82\xa1v\x01\xa1k\xa1x" + nesting) == "malformed"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda m: m["rewards"].update(d="<f8"), "dtype"),
        (lambda m: m["state"]["positions"].update(d="<i4"), "dtype"),
        (lambda m: m["actions"].update(s=[5, N + 1]), "shape"),
        (lambda m: m["lakes"].update(s=[4]), "shape"),
        (lambda m: m["state"]["trail"].update(s=[5, N, T, 3]), "shape"),
        (lambda m: m["state"]["idleness"].update(b=m["state"]["idleness"]["b"][:-1]), "shape"),
        (lambda m: m["valid"].update(b=b"\x02" + m["valid"]["b"][1:]), "value"),
        (lambda m: m.update(seq=-1), "value"),
        (lambda m: m.update(worker=2**63), "value"),
        (lambda m: m.update(version="1"), "value"),
    ],
)
def test_step_batch_field_rejections(change, expected):
    assert reason(CODEC.decode_step_batch, edit(CODEC.encode_step_batch(random_batch()), change)) == expected


def _batch_with(**changes) -> bytes:
    return CODEC.encode_step_batch(dataclasses.replace(random_batch(), **changes))


def _state_with(**changes) -> StepState:
    return dataclasses.replace(random_batch().state, **changes)


def test_step_batch_value_rejections():
    batch = random_batch()
    rewards = batch.rewards.copy()
    rewards[1, 2] = np.nan
    assert reason(CODEC.decode_step_batch, _batch_with(rewards=rewards)) == "non_finite"
    rewards[1, 2] = np.inf
    assert reason(CODEC.decode_step_batch, _batch_with(rewards=rewards)) == "non_finite"
    actions = batch.actions.copy()
    actions[0, 0] = 8
    assert reason(CODEC.decode_step_batch, _batch_with(actions=actions)) == "value"
    lakes = batch.lakes.copy()
    lakes[1] = lakes[0]
    assert reason(CODEC.decode_step_batch, _batch_with(lakes=lakes)) == "value"
    lakes[1] = LIMITS.max_lakes
    assert reason(CODEC.decode_step_batch, _batch_with(lakes=lakes)) == "value"
    for row, col in ((H, 0), (0, W), (-1, 0), (-1, -1)):
        positions = batch.state.positions.copy()
        positions[2, 1] = (row, col)
        assert reason(CODEC.decode_step_batch, _batch_with(state=_state_with(positions=positions))) == "value"
    for cell in ((-1, 3), (H, W)):
        trail = batch.state.trail.copy()
        trail[0, 0, 3] = cell
        assert reason(CODEC.decode_step_batch, _batch_with(state=_state_with(trail=trail))) == "value"


def test_step_batch_row_limits():
    largest = random_batch(rows=LIMITS.max_lakes)
    assert len(CODEC.decode_step_batch(CODEC.encode_step_batch(largest)).lakes) == LIMITS.max_lakes
    data = CODEC.encode_step_batch(random_batch(rows=1))
    assert reason(CODEC.decode_step_batch, edit(data, lambda m: m["state"]["idleness"].update(s=[0, H, W], b=b""))) == "shape"


def test_sample_request_rejections():
    data = CODEC.encode_sample_request(8, 0.5, 1)
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(0, 0.5, 1)) == "value"
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(LIMITS.max_sample + 1, 0.5, 1)) == "value"
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(8, 1.5, 1)) == "value"
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(8, float("nan"), 1)) == "value"
    assert reason(CODEC.decode_sample_request, CODEC.encode_sample_request(8, 0.5, -1)) == "value"
    assert reason(CODEC.decode_sample_request, edit(data, lambda m: m.update(beta=1))) == "value"


def test_sample_rejections():
    sample = random_sample()
    agent = sample.agent.copy()
    agent[0] = N
    assert reason(CODEC.decode_sample, CODEC.encode_sample(dataclasses.replace(sample, agent=agent), 1)) == "value"
    weight = sample.info.weight.copy()
    weight[3] = np.nan
    info = dataclasses.replace(sample.info, weight=weight)
    assert reason(CODEC.decode_sample, CODEC.encode_sample(dataclasses.replace(sample, info=info), 1)) == "non_finite"
    index = sample.info.index.copy()
    index[0] = -1
    info = dataclasses.replace(sample.info, index=index)
    assert reason(CODEC.decode_sample, CODEC.encode_sample(dataclasses.replace(sample, info=info), 1)) == "value"
    short = dataclasses.replace(sample, next_state=random_sample(rows=5).next_state)
    assert reason(CODEC.decode_sample, CODEC.encode_sample(short, 1)) == "shape"
    big = random_sample(rows=LIMITS.max_sample + 1)
    assert reason(Codec(dataclasses.replace(LIMITS, max_message_bytes=1 << 20)).decode_sample,
                  CODEC.encode_sample(big, 1)) == "shape"


def test_priorities_rejections():
    ok = np.arange(4)
    assert reason(CODEC.decode_priorities, CODEC.encode_priorities(ok, ok, np.array([1.0, -0.5, 1.0, 1.0]))) == "value"
    assert reason(CODEC.decode_priorities, CODEC.encode_priorities(ok, ok, np.array([1.0, np.inf, 1, 1]))) == "non_finite"
    assert reason(CODEC.decode_priorities, CODEC.encode_priorities(ok, ok[:3], np.ones(4))) == "shape"
    assert reason(CODEC.decode_priorities, CODEC.encode_priorities(ok[:0], ok[:0], np.ones(0))) == "shape"


def test_credits_rejections():
    data = CODEC.encode_credits(5, np.arange(3))
    assert reason(CODEC.decode_credits, edit(data, lambda m: m.update(share=-1))) == "value"
    assert reason(CODEC.decode_credits, edit(data, lambda m: m.update(share=2.5))) == "value"
    assert reason(CODEC.decode_credits, CODEC.encode_credits(5, np.array([1, -1]))) == "value"
    assert reason(CODEC.decode_credits, CODEC.encode_credits(5, np.arange(0))) == "shape"
    many = Codec(dataclasses.replace(LIMITS, max_workers=2))
    assert reason(many.decode_credits, data) == "shape"
    assert reason(CODEC.decode_credits, edit(data, lambda m: m.update(extra=1))) == "keys"
    assert reason(CODEC.decode_credits, CODEC.encode_priorities(np.arange(3), np.arange(3), np.ones(3))) == "kind"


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
    assert drops.counts == {"a": 40_000, "b": 40_000} and seen == sorted(seen)  # and the threads are gone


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


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=512), which=st.integers(0, len(DECODERS) - 1))
def test_random_bytes_decode_or_raise_decode_error(data, which):
    _decode_or_reject(DECODERS[which], data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.integers(0, len(VALID) - 1),
    edits=st.lists(st.tuples(st.integers(0, 2**20), st.integers(0, 255), st.sampled_from(["set", "insert", "delete"])),
                   min_size=1, max_size=6),
    cut=st.one_of(st.none(), st.integers(0, 2**20)),
)
def test_mutated_messages_decode_or_raise_decode_error(which, edits, cut):
    data = mutate(VALID[which], edits, cut)
    for decoder in DECODERS:
        _decode_or_reject(decoder, data)


def mutate(message: bytes, edits, cut, targets: list[int] | None = None) -> bytes:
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


@settings(max_examples=200, deadline=None)
@given(value=st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8) | st.binary(max_size=16),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=4), children, max_size=4),
    max_leaves=12,
), field=st.sampled_from(["lakes", "state", "seq", "rewards", "v", "k"]))
def test_well_formed_msgpack_with_wrong_values_raises_decode_error(value, field):
    data = edit(VALID[0], lambda m: m.update({field: value}))
    _decode_or_reject(CODEC.decode_step_batch, data)


# ---------------------------------------------------------------------------------------------- fast paths
def _reference_cells_ok(positions: np.ndarray, trail: np.ndarray) -> tuple[bool, bool]:
    """The cell rules as plain numpy: positions on the map; trail entries on it or (-1, -1)."""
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
    data = CODEC.encode_step_batch(random_batch(rows=2))
    data = edit(data, lambda m: (m["state"]["positions"].update(b=positions.tobytes()),
                                 m["state"]["trail"].update(b=trail.tobytes())))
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
@given(values=st.lists(st.integers(-(2**63), 2**63 - 1) | st.integers(0, 300), max_size=200), high=st.integers(1, 300),
       offset=st.integers(0, 7))
@example(values=list(range(100)), high=100, offset=3)  # past _PAIRWISE: distinct, all below
@example(values=list(range(99)) + [5], high=300, offset=1)  # past it: one twice
@example(values=list(range(99)) + [-1], high=300, offset=0)  # past it: one negative
def test_lakes_are_checked_in_the_bytes_as_distinct_below_says(values, high, offset):
    """Both ways of the check in the bytes (pairwise up to checks._PAIRWISE values, a table of flags past it), at any
    alignment, against the check of the decoded array."""
    array = np.array(values, dtype=np.int64)
    data = np.frombuffer(bytes(offset) + array.astype("<i8").tobytes(), np.uint8)
    span = np.array([offset, offset + 8 * len(values)], dtype=np.int64)
    assert checks._distinct_below_at(data, span, high) == checks.distinct_below(array, high)


def test_values_at_the_edges_of_their_ranges():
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
    for cell in ((-2, -2), (0, -1), (H, 0), (0, W)):
        trail[0, 0, 0] = cell
        assert reason(CODEC.decode_step_batch, _batch_with(state=_state_with(trail=trail[[0, 1, 2, 0, 1]]))) == "value"
    assert reason(CODEC.decode_step_batch, _batch_with(lakes=np.array([-1, 0, 1, 2, 3]))) == "value"
    actions = random_batch().actions.copy()
    actions[0, 0] = -2
    assert reason(CODEC.decode_step_batch, _batch_with(actions=actions)) == "value"
    sample = random_sample()
    edges = dataclasses.replace(sample, agent=np.arange(6) % N, action=np.arange(6) + 2)
    assert_same(edges, CODEC.decode_sample(CODEC.encode_sample(edges, 1))[1])
    for name, bad in (("agent", -1), ("action", 8), ("action", -1), ("version", -(2**63))):
        values = getattr(sample, name).copy()
        values[1] = bad
        data = CODEC.encode_sample(dataclasses.replace(sample, **{name: values}), 1)
        assert reason(CODEC.decode_sample, data) == "value"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda m: m["actions"].update(s=[float(d) for d in m["actions"]["s"]]), "shape"),
        (lambda m: m["state"]["trail"].update(s=[1.0, N, T, 2]), "shape"),
        (lambda m: m["lakes"].update(s=[True]), "shape"),
        (lambda m: m["rewards"].update(s=[True, N]), "shape"),
        (lambda m: m["first"].update(b=m["first"]["b"].decode("latin-1")), "malformed"),
        (lambda m: m["valid"].update(b=m["valid"]["b"] + b"\x00"), "shape"),
        (lambda m: m["terminated"].update(d="|u1"), "dtype"),
        (lambda m: m["state"]["active"].update(b=b"\xff" * len(m["state"]["active"]["b"])), "value"),
        (lambda m: m["state"]["idleness"].update(s=[1, H, W, 1]), "shape"),
        (lambda m: m["state"]["idleness"].update(s=[LIMITS.max_lakes + 1, H, W]), "shape"),
        (lambda m: m["state"]["idleness"].update(s="1"), "shape"),
        (lambda m: m["state"].update(idleness=[1]), "malformed"),
        (lambda m: m["lakes"].pop("d") and m["lakes"].update(x="<i8"), "keys"),
    ],
)
def test_maps_that_only_look_expected_are_rejected(change, expected):
    """A one-row message, whose shapes hold 1s: True and 1.0 compare equal to them."""
    assert reason(CODEC.decode_step_batch, edit(CODEC.encode_step_batch(random_batch(rows=1)), change)) == expected


@settings(max_examples=300, deadline=None)
@given(
    key=st.sampled_from(["b", "d", "s"]),
    value=st.none() | st.booleans() | st.integers(-2, 2**63) | st.floats(allow_nan=False) | st.text(max_size=4)
    | st.binary(max_size=24) | st.lists(st.integers(0, 8) | st.floats(0, 8) | st.booleans(), max_size=4),
    rows=st.integers(1, 3),
)
def test_fast_array_maps_agree_with_the_full_check(key, value, rows):
    """_take gives what _array gives (the same array, or the same reason) for maps with one entry changed."""
    batch = random_batch(rows=rows)
    fields = CODEC._rows_of(rows)
    for name, field in (("rewards", fields.rewards), ("terminated", fields.terminated), ("lakes", fields.lakes)):
        array = np.asarray(getattr(batch, name), dtype=field.dtype)
        for changed in ({"b": array.tobytes(), "d": field.dtype.str, "s": list(array.shape)} | {key: value},
                        {"b": array.tobytes(), "d": field.dtype.str, "s": list(array.shape)}):
            outcomes = []
            for check in (codec_module._take, lambda v, f: codec_module._array(v, f.name, f.dtype, f.shape)):
                try:
                    got = check(changed, field)
                    outcomes.append((got.dtype, got.shape, got.tobytes(), got.flags.writeable))
                except DecodeError as error:
                    outcomes.append(error.reason)
            assert outcomes[0] == outcomes[1]


def test_encoder_takes_non_contiguous_arrays():
    batch = random_batch()
    strided = dataclasses.replace(
        batch, rewards=np.asfortranarray(batch.rewards),
        state=dataclasses.replace(batch.state, idleness=np.asfortranarray(batch.state.idleness),
                                  trail=batch.state.trail.copy(order="F")),
    )
    assert CODEC.encode_step_batch(strided) == CODEC.encode_step_batch(batch)
    assert_same(batch, CODEC.decode_step_batch(CODEC.encode_step_batch(strided)))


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


def _kernels() -> dict:
    """The checks, skim and screen kernels the decoders call (the private ones are compiled into them)."""
    return {
        f"{module.__name__}.{name}": value for module in (checks, skim, screen) for name, value in vars(module).items()
        if isinstance(value, numba.core.dispatcher.Dispatcher) and not name.startswith("_")
    }


def test_warm_up_compiles_every_check_the_decoders_call():
    CODEC.warm_up()
    signatures = {name: list(kernel.signatures) for name, kernel in _kernels().items()}
    assert len(signatures) == 14 and all(signatures.values()), signatures
    CODEC.decode_step_batch(CODEC.encode_step_batch(random_batch()))
    CODEC.decode_sample(CODEC.encode_sample(random_sample(), 1))
    CODEC.decode_priorities(CODEC.encode_priorities(np.arange(3), np.arange(3), np.ones(3)))
    CODEC.decode_credits(CODEC.encode_credits(1, np.arange(3)))
    test_step_batch_value_rejections()
    test_step_batch_field_rejections(lambda m: m["valid"].update(s=[5, N + 1]), "shape")
    test_sample_rejections()
    test_priorities_rejections()
    assert {name: list(kernel.signatures) for name, kernel in _kernels().items()} == signatures


def test_compiled_checks_load_from_the_cache_in_a_fresh_process():
    CODEC.warm_up()  # compiles, and writes the cache, where this process is the first
    script = (
        "import json, numba\n"
        "from distpatrol.transport import checks, screen, skim\n"
        "from distpatrol.transport.codec import Codec, Limits\n"
        "Codec(Limits(n_agents=2, height=3, width=4, trail_length=2)).warm_up()\n"
        "kernels = [v for m in (checks, skim, screen) for k, v in vars(m).items() if isinstance(v, numba.core.dispatcher.Dispatcher) and k[0] != '_']\n"
        "print(json.dumps([[sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values())] for k in kernels]))\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    counts = json.loads(result.stdout.strip().splitlines()[-1])
    assert len(counts) == len(_kernels()) and all(hits >= 1 and misses == 0 for hits, misses in counts), counts


def _bad_cells(m):
    m["state"]["positions"]["b"] = b"\xff" * len(m["state"]["positions"]["b"])


def _bad_lakes(m):
    m["lakes"]["b"] = m["lakes"]["b"][:8] * (len(m["lakes"]["b"]) // 8)


def _bad_actions(m):
    m["actions"]["b"] = b"\x08" * len(m["actions"]["b"])


def _bad_rewards(m):
    m["rewards"]["b"] = np.full(len(m["rewards"]["b"]) // 4, np.nan, np.float32).tobytes()


@pytest.mark.parametrize(
    ("faults", "expected", "field"),
    [
        ((_bad_cells, _bad_rewards), "value", "state.positions"),
        ((_bad_cells, lambda m: m["lakes"].update(d="<i4")), "value", "state.positions"),
        ((lambda m: m["state"]["trail"].update(d="<i4"), _bad_lakes), "dtype", "state.trail"),
        ((_bad_lakes, _bad_actions, lambda m: m["first"].update(s=[9])), "value", "lakes"),
        ((_bad_actions, lambda m: m["first"].update(s=[9])), "value", "actions"),
        ((_bad_actions, lambda m: m["actions"].update(d="|u1")), "dtype", "actions"),
        ((lambda m: m["first"].update(s=[9]), _bad_rewards), "shape", "first"),
        ((_bad_rewards, lambda m: m["terminated"].update(d="<i8")), "non_finite", "rewards"),
        ((_bad_rewards, lambda m: m["valid"].update(b=b"\x02" * len(m["valid"]["b"]))), "non_finite", "rewards"),
        ((lambda m: m["valid"].update(b=b"\x02" * len(m["valid"]["b"])),), "value", "valid"),
        ((lambda m: m["terminated"].pop("s"), lambda m: m["valid"].update(d="<i8")), "keys", "terminated"),
    ],
)
def test_the_first_fault_in_field_order_gives_the_reason(faults, expected, field):
    """The arrays' maps are checked before all values at once: a message with faults still names the first."""
    with pytest.raises(DecodeError, match=f"^{expected}: {field}") as info:
        CODEC.decode_step_batch(edit(CODEC.encode_step_batch(random_batch()), lambda m: [f(m) for f in faults]))
    assert info.value.reason == expected


def test_a_big_message_leaves_no_big_packer_behind(monkeypatch):
    monkeypatch.setattr(codec_module, "_PACKER_KEEPS_BYTES", 1000)
    small, big = CODEC.encode_sample_request(4, 0.5, 1), CODEC.encode_sample(random_sample(), 1)
    assert len(small) < 1000 < len(big)
    assert CODEC.encode_sample(random_sample(), 1) == big and not hasattr(codec_module._packers, "packer")
    assert CODEC.encode_sample_request(4, 0.5, 1) == small and hasattr(codec_module._packers, "packer")
    assert_same(random_sample(), CODEC.decode_sample(CODEC.encode_sample(random_sample(), 1))[1])


# ---------------------------------------------------------------------------------------------- in-place read
def screened(data: bytes, kind: str = "step_batch") -> int:
    """The compiled screen's code for `data`, a message that starts as a canonical one of its kind."""
    if kind == "step_batch":
        layout = CODEC._step_layout(codec_module._peek_rows(data))
        return screen.step_batch(data, screen.ANY_WORKER, 0, layout.screen_table)[0]
    layout = CODEC._priority_layout(codec_module._peek_rows(data, codec_module._PRIORITY_HEAD, codec_module._PRIORITY_ROWS_AT))
    return screen.priorities(data, layout.screen_table)[0]


def _same_as_msgpack(data: bytes, kind: str = "step_batch") -> None:
    """The decoder of `kind` (in place where it can), its returning reader and the msgpack path refuse `data` for the
    same reason, or agree on what it holds."""
    reference, decode, read = {
        "step_batch": (CODEC._unpack_step_batch, CODEC.decode_step_batch, CODEC.read_step_batch),
        "priorities": (CODEC._unpack_priorities, CODEC.decode_priorities, CODEC.read_priorities),
    }[kind]
    try:
        expected = reference(data)
    except DecodeError as error:
        assert reason(decode, data) == refusal(read, data) == error.reason
    else:
        assert_same(expected, decode(data))
        assert_same(expected, read(data))


@pytest.mark.parametrize("rows", [1, 2, 5, 8])
def test_step_batches_are_written_canonically_and_read_in_place(rows):
    data = CODEC.encode_step_batch(random_batch(rows=rows))
    assert msgpack.packb(msgpack.unpackb(data)) == data  # what msgpack writes for the same map
    assert screened(data) == screen.IN_PLACE
    assert_same(CODEC._unpack_step_batch(data), CODEC.decode_step_batch(data))


def test_a_step_batch_in_another_key_order_decodes_the_same():
    data = CODEC.encode_step_batch(random_batch())
    reordered = msgpack.packb(dict(reversed(msgpack.unpackb(data).items())))
    assert reordered != data
    assert_same(CODEC.decode_step_batch(data), CODEC.decode_step_batch(reordered))


def test_in_place_views_are_aligned_and_read_only():
    decoded = CODEC.decode_step_batch(CODEC.encode_step_batch(random_batch()))
    for array in (decoded.lakes, decoded.rewards, decoded.state.positions, decoded.state.trail):
        assert array.flags.aligned and not array.flags.writeable
    assert CODEC._step_layout(5).record.fields["f0"][1] % 8  # lakes sit unaligned in the message: copied


@pytest.mark.parametrize("worker, seq, version", [(0, 0, 0), (127, 128, 2**16), (2**32, 2**40, 2**63 - 1)])
def test_ints_of_every_width_round_trip(worker, seq, version):
    batch = dataclasses.replace(random_batch(), worker=worker, seq=seq, version=version)
    data = CODEC.encode_step_batch(batch)
    assert screened(data) == screen.IN_PLACE  # the screen read the ints itself
    assert_same(batch, CODEC.decode_step_batch(data))


@pytest.mark.parametrize("field, value", [("worker", 2**63), ("seq", -1), ("version", 2**64 - 1)])
def test_ints_out_of_range_are_refused_as_the_msgpack_path_refuses_them(field, value):
    data = CODEC.encode_step_batch(dataclasses.replace(random_batch(), **{field: value}))
    assert reason(CODEC.decode_step_batch, data) == "value"
    _same_as_msgpack(data)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    rows=st.integers(1, 8),
    edits=st.lists(st.tuples(st.integers(0, 2**20), st.integers(0, 255), st.sampled_from(["set", "insert", "delete"])),
                   min_size=1, max_size=3),
    in_header=st.booleans(),
    cut=st.one_of(st.none(), st.integers(0, 2**20)),
)
def test_mutated_step_batches_get_the_msgpack_paths_outcome(rows, edits, in_header, cut):
    data = CODEC.encode_step_batch(random_batch(seed=rows, rows=rows))
    layout = CODEC._step_layout(rows)
    # Most bytes are array data: aim half the edits at the constant pieces and the ints, where the layout lives.
    targets = [at + i for piece, at in layout.consts for i in range(len(piece))] + list(range(layout.end, len(data)))
    _same_as_msgpack(mutate(data, edits, cut, targets if in_header else None))


@pytest.mark.parametrize("field, byte, value", [
    (1, 0, 2),  # first: a bool byte that is not 0 or 1
    (0, 0, 9),  # lakes: an index past max_lakes (8)
    (7, 0, 9),  # actions: past 7
    (4, 1, 0x7F),  # positions: the high byte of a row, off the map
])
def test_bad_values_inside_the_data_are_refused_with_the_msgpack_paths_reason(field, byte, value):
    data = bytearray(CODEC.encode_step_batch(random_batch()))
    data[CODEC._step_layout(5).record.fields[f"f{field}"][1] + byte] = value
    assert reason(CODEC.decode_step_batch, bytes(data)) == "value"
    _same_as_msgpack(bytes(data))


def test_a_step_batch_cut_short_is_refused_in_place_as_malformed():
    data = CODEC.encode_step_batch(random_batch())
    layout = CODEC._step_layout(5)
    for cut in (codec_module._ROWS_AT + 3, layout.end // 2, layout.end - 1):
        assert screened(data[:cut]) == checks.TRUNCATED  # refused without a walk or msgpack
        assert refusal(CODEC.read_step_batch, data[:cut]) == "malformed"
        _same_as_msgpack(data[:cut])
    spliced = bytearray(data[: layout.end // 2])
    spliced[20] ^= 0xFF  # a constant byte changed as well (a key's, now not ASCII): not this layout, left to msgpack
    assert screened(bytes(spliced)) == skim.FALLBACK
    _same_as_msgpack(bytes(spliced))


def test_value_faults_are_refused_in_place_as_the_msgpack_path_refuses_them():
    batch = random_batch()
    rewards = batch.rewards.copy()
    rewards[1, 2] = np.nan
    data = bytearray(CODEC.encode_step_batch(dataclasses.replace(batch, rewards=rewards)))
    assert screened(bytes(data)) == checks.REWARDS and refusal(CODEC.read_step_batch, bytes(data)) == "non_finite"
    _same_as_msgpack(bytes(data))
    # a bad bool byte in `valid` comes after the rewards: their fault is met first, as on the msgpack path
    data[CODEC._step_layout(5).record.fields["f10"][1]] = 2
    assert screened(bytes(data)) == checks.REWARDS and refusal(CODEC.read_step_batch, bytes(data)) == "non_finite"
    _same_as_msgpack(bytes(data))
    # in `first`, before the rewards: the bool fault is met first
    data[CODEC._step_layout(5).record.fields["f1"][1]] = 2
    assert reason(CODEC.decode_step_batch, bytes(data)) == "value"
    _same_as_msgpack(bytes(data))


def _dtype_at(layout, field: int) -> int:
    """Where the dtype string of array `field` (layout order) sits in a message of `layout`."""
    mask = screen._unpack_layout(layout.screen_table)[5]
    start = np.flatnonzero(mask)[3 * field]
    piece, offset = layout.consts[field]
    return offset + int(start) - sum(len(p) for p, _ in layout.consts[:field])


def _loose(data: bytes, layout, kind: str = "step_batch") -> bool:
    """Whether the canonical check finds `data` of `layout`'s structure with other dtype strings (checks.LOOSE)."""
    _, _, pieces, spans, template, mask, _ = screen._unpack_layout(layout.screen_table)
    view = np.frombuffer(data, np.uint8)
    if kind == "step_batch":
        code = checks._canonical_step_fault(view, template, mask, pieces, spans, H, W, LIMITS.max_lakes)
    else:
        code = checks._canonical_priorities_fault(view, template, mask, pieces, spans)
    return code == checks.LOOSE


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    field=st.integers(0, len(skim.FIELDS) - 1),
    dtype=st.one_of(st.sampled_from([b"<f4", b"<f8", b"|u1", b"<i2", b"|b1", b"<i8"]), st.binary(min_size=3, max_size=3)),
    faults=st.lists(st.sampled_from([_bad_cells, _bad_lakes, _bad_actions, _bad_rewards]), max_size=2),
)
def test_a_canonical_step_batch_with_another_dtype_string_gets_the_msgpack_paths_outcome(field, dtype, faults):
    """Judged from its layout's walk, without one of its own, where its other bytes are the layout's."""
    data = edit(CODEC.encode_step_batch(random_batch()), lambda m: [f(m) for f in faults])
    layout = CODEC._step_layout(5)
    at = _dtype_at(layout, field)
    assert data[at : at + 3] == layout.fields[field].dtype_str.encode()
    changed = data[:at] + dtype + data[at + 3 :]
    assert _loose(changed, layout) == (changed != data and max(dtype) < 0x80)
    _same_as_msgpack(changed)


@pytest.mark.parametrize("field", range(3))
@pytest.mark.parametrize("dtype", [b"<f4", b"<i8", b"<f8", b"\xff<8"])
def test_a_canonical_priority_update_with_another_dtype_string_gets_the_msgpack_paths_outcome(field, dtype):
    data = CODEC.encode_priorities(np.arange(4), np.zeros(4, np.int64), np.ones(4))
    layout = CODEC._priority_layout(4)
    at = _dtype_at(layout, field)
    changed = data[:at] + dtype + data[at + 3 :]
    assert _loose(changed, layout, "priorities") == (changed != data and max(dtype) < 0x80)
    _same_as_msgpack(changed, "priorities")


@pytest.mark.parametrize(("worker", "next_seq", "expected"), [
    (3, 0, None), (3, 7, None), (3, 8, "duplicate"), (2, 0, "worker"), (-2, 0, "worker"), (screen.ANY_WORKER, 99, None),
])
def test_a_batch_of_another_worker_or_a_sequence_number_taken_in_is_refused_on_its_header(worker, next_seq, expected):
    batch = dataclasses.replace(random_batch(), worker=3, seq=7)
    result = CODEC.read_step_batch(CODEC.encode_step_batch(batch), worker, next_seq)
    if expected is None:
        assert_same(batch, result)
    else:
        assert isinstance(result, DecodeError) and result.reason == expected
    rewards = batch.rewards.copy()
    rewards[0, 0] = np.nan  # a fault in the arrays: the header is judged first
    result = CODEC.read_step_batch(CODEC.encode_step_batch(dataclasses.replace(batch, rewards=rewards)), worker, next_seq)
    assert result.reason == (expected or "non_finite")


def test_a_restarted_worker_s_first_batch_is_taken_whatever_came_before():
    batch = dataclasses.replace(random_batch(), worker=3, seq=0)
    assert_same(batch, CODEC.read_step_batch(CODEC.encode_step_batch(batch), 3, 10**6))


# ---------------------------------------------------------------------------------------------- skim
_VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(2**64), 2**64 - 1), st.floats(allow_nan=True),
              st.text(alphabet="<|>abcdefgisuv0123456789", max_size=70), st.binary(max_size=40)),
    lambda inner: st.one_of(st.lists(inner, max_size=10), st.dictionaries(st.sampled_from("bdsvk"), inner, max_size=4)),
    max_leaves=8,
)


def _shuffled(value, rng):
    """`value` with the entries of every map, at every depth, in a random order."""
    if isinstance(value, dict):
        items = [(k, _shuffled(v, rng)) for k, v in value.items()]
        return dict(items[i] for i in rng.permutation(len(items)))
    return value


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 8),
    edits=st.lists(st.tuples(
        st.sampled_from(["top", "state", "lakes", "first", "actions", "rewards", "terminated", "valid", "idleness",
                         "estimate", "positions", "active", "trail"]),
        st.sampled_from(["b", "d", "s", "whole", "pop", "extra", "int", "bools", "rows"]),
        _VALUES,
    ), max_size=3),
)
def test_skimmed_step_batches_in_any_key_order_get_the_msgpack_paths_outcome(seed, rows, edits):
    rng = np.random.default_rng(seed)
    msg = msgpack.unpackb(CODEC.encode_step_batch(random_batch(seed=seed % 97, rows=rows)))
    for where, what, value in edits:
        if where == "top":
            key = ["v", "k", "worker", "seq", "version"][rng.integers(5)]
            if what == "pop":
                msg.pop(key, None)
            elif what == "extra":
                msg[str(value)[:8]] = value
            else:
                msg[key] = value if what == "whole" else int(rng.integers(-3, 3)) * 2**62
            continue
        target = msg if where == "state" else (msg["state"] if where in STATE_FIELDS else msg)
        if where == "state" or not isinstance(target, dict) or where not in target or not isinstance(target[where], dict):
            if where == "state":
                msg["state"] = value if what == "whole" else msg["state"]
            continue
        array = target[where]
        if what == "whole":
            target[where] = value
        elif what == "bools" and "b" in array and isinstance(array["b"], bytes) and array["b"]:
            data = bytearray(array["b"])
            data[rng.integers(len(data))] = int(rng.integers(0, 256))
            array["b"] = bytes(data)
        else:
            _edit_array(array, what, value, rng)
    data = _packed_shuffled(msg, rng)
    if data is not None:
        _same_as_msgpack(data)


def _edit_array(array: dict, what: str, value, rng) -> None:
    """One edit of an array map: an entry dropped, an extra one, its row count moved, or its b, d or s replaced."""
    if what == "pop":
        array.pop(["b", "d", "s"][rng.integers(3)], None)
    elif what == "extra":
        array[["x", "bb", 1][rng.integers(3)]] = value
    elif what == "rows" and isinstance(array.get("s"), list) and array["s"] and type(array["s"][0]) is int:
        array["s"][0] += int(rng.integers(-2, 3))
    elif what in ("b", "d", "s"):
        array[what] = value


def _packed_shuffled(msg: dict, rng) -> bytes | None:
    """`msg` packed with the entries of every map in a random order; None where msgpack cannot pack it."""
    try:
        return msgpack.packb(_shuffled(msg, rng), use_bin_type=True)
    except (TypeError, ValueError, OverflowError):
        return None


STATE_FIELDS = ("idleness", "estimate", "positions", "active", "trail")


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 6),
    edits=st.lists(st.tuples(
        st.sampled_from(["v", "k", "index", "generation", "priorities", "extra"]),
        st.sampled_from(["b", "d", "s", "whole", "pop", "extra", "rows", "value"]),
        _VALUES,
    ), max_size=3),
)
def test_skimmed_priority_updates_in_any_key_order_get_the_msgpack_paths_outcome(seed, rows, edits):
    rng = np.random.default_rng(seed)
    msg = msgpack.unpackb(CODEC.encode_priorities(rng.integers(0, 99, rows), rng.integers(0, 9, rows), rng.random(rows)))
    for where, what, value in edits:
        if where in ("v", "k", "extra") or what == "whole":
            if what == "pop":
                msg.pop(where, None)
            else:
                msg[where if where != "extra" else str(value)[:8]] = value
            continue
        array = msg.get(where)
        if not isinstance(array, dict):
            continue
        if what == "value" and isinstance(array.get("b"), bytes) and len(array["b"]) >= 8:
            data = bytearray(array["b"])  # its top two bytes: a negative int, a NaN, -0.0 or a negative float
            at = 8 * int(rng.integers(len(data) // 8)) + 6
            data[at : at + 2] = [b"\x00\x80", b"\xf8\x7f", b"\x00\x80", b"\xf0\xbf"][rng.integers(4)]
            if rng.integers(2):
                data[at - 6 : at] = bytes(6)  # -0.0 (and 0x8000... as an int)
            array["b"] = bytes(data)
        else:
            _edit_array(array, what, value, rng)
    data = _packed_shuffled(msg, rng)
    if data is not None:
        _same_as_msgpack(data, "priorities")


def test_priority_updates_in_other_key_orders_are_read_and_refused_without_msgpack(monkeypatch):
    rng = np.random.default_rng(4)
    ok = msgpack.unpackb(CODEC.encode_priorities(np.arange(4), np.arange(4), np.ones(4)))
    wrong_dtype = {**ok, "priorities": {**ok["priorities"], "d": "<f4"}}
    too_many = msgpack.unpackb(CODEC.encode_priorities(np.arange(LIMITS.max_sample + 1), np.arange(LIMITS.max_sample + 1),
                                                       np.ones(LIMITS.max_sample + 1)))
    monkeypatch.setattr(codec_module, "_parse", None)  # any msgpack parse would now fail
    update = CODEC.decode_priorities(msgpack.packb(_shuffled(ok, rng)))
    assert update.index.tolist() == update.generation.tolist() == [0, 1, 2, 3] and update.priorities.tolist() == [1.0] * 4
    assert reason(CODEC.decode_priorities, msgpack.packb(_shuffled(wrong_dtype, rng))) == "dtype"
    assert reason(CODEC.decode_priorities, msgpack.packb(too_many)) == "shape"
    not_a_map = CODEC.read_priorities(msgpack.packb({**ok, "priorities": 7}))  # named as the field, not the message
    assert str(not_a_map).startswith("malformed: priorities: not a map"), str(not_a_map)


def test_skim_reads_messages_in_other_key_orders_and_refuses_their_faults_without_msgpack(monkeypatch):
    rng = np.random.default_rng(3)
    batch = random_batch()
    wrong_dtype = msgpack.unpackb(CODEC.encode_step_batch(batch))
    wrong_dtype["rewards"]["d"] = "<f8"
    messages = [msgpack.packb(_shuffled(msgpack.unpackb(CODEC.encode_step_batch(batch)), rng)) for _ in range(5)]
    monkeypatch.setattr(codec_module, "_parse", None)  # any msgpack parse of a StepBatch would now fail
    for data in messages:
        assert_same(batch, CODEC.decode_step_batch(data))
    assert reason(CODEC.decode_step_batch, msgpack.packb(_shuffled(wrong_dtype, rng))) == "dtype"
    wrong_shape = dataclasses.replace(batch, actions=np.zeros((5, N + 1), np.int8))
    assert reason(CODEC.decode_step_batch, CODEC.encode_step_batch(wrong_shape)) == "shape"


def test_skim_leaves_what_it_does_not_model_to_msgpack():
    msg = msgpack.unpackb(CODEC.encode_step_batch(random_batch()))
    msg["rewards"]["x"] = msgpack.ExtType(5, b"")
    with_ext = msgpack.packb(msg)
    assert CODEC._skim_step_batch(with_ext) is None
    assert reason(CODEC.decode_step_batch, with_ext) == "keys"  # msgpack reads it: an unexpected key
    _same_as_msgpack(with_ext)


# ---------------------------------------------------------------------------------------------- priorities in place
@pytest.mark.parametrize("rows", [1, 3, 32])
def test_priorities_are_written_canonically_and_read_in_place(rows):
    rng = np.random.default_rng(rows)
    data = CODEC.encode_priorities(rng.integers(0, 99, rows), rng.integers(0, 9, rows), rng.random(rows))
    assert msgpack.packb(msgpack.unpackb(data)) == data  # what msgpack writes for the same map
    assert screened(data, "priorities") == screen.IN_PLACE
    assert_same(CODEC._unpack_priorities(data), CODEC.decode_priorities(data))


@pytest.mark.parametrize(("field", "value", "expected"), [
    ("index", -1, "value"), ("generation", -5, "value"), ("priorities", -0.5, "value"), ("priorities", np.nan, "non_finite"),
    ("priorities", -np.inf, "non_finite"), ("priorities", -0.0, None),
])
def test_priority_values_are_refused_in_place_as_the_msgpack_path_refuses_them(field, value, expected):
    arrays = {"index": np.arange(4), "generation": np.zeros(4, np.int64), "priorities": np.ones(4)}
    arrays[field] = arrays[field].astype(np.float64 if field == "priorities" else np.int64)
    arrays[field][2] = value
    data = CODEC.encode_priorities(arrays["index"], arrays["generation"], arrays["priorities"])
    if expected is None:
        assert CODEC.decode_priorities(data).priorities[2] == 0.0
    else:
        assert screened(data, "priorities") in (checks.INDEX, checks.GENERATION, checks.NEGATIVE, checks.NON_FINITE)
        assert refusal(CODEC.read_priorities, data) == expected  # refused in place, without a walk or msgpack
    _same_as_msgpack(data, "priorities")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    rows=st.integers(1, 32),
    edits=st.lists(st.tuples(st.integers(0, 2**16), st.integers(0, 255), st.sampled_from(["set", "insert", "delete"])),
                   min_size=1, max_size=3),
    cut=st.one_of(st.none(), st.integers(0, 2**16)),
)
def test_mutated_priority_updates_get_the_msgpack_paths_outcome(rows, edits, cut):
    rng = np.random.default_rng(rows)
    data = CODEC.encode_priorities(rng.integers(0, 99, rows), rng.integers(0, 9, rows), rng.random(rows) - 0.1)
    _same_as_msgpack(mutate(data, edits, cut, None), "priorities")


@pytest.mark.parametrize("kind, extra, expected", [
    ("step_batch", msgpack.ExtType(1, b"x"), "malformed"),  # an ext: skim leaves it to msgpack
    ("priorities", 1, "keys"),
])
def test_a_returned_refusal_keeps_no_frame_of_its_receiver_alive(kind, extra, expected):
    """Found by chaos hostile: a refusal returned with its traceback held the caller's frame, with its buffers."""
    import gc
    import weakref

    class Buffers:
        pass

    data = msgpack.packb({"v": SCHEMA_VERSION, "k": kind, "extra": extra})  # refused on the msgpack path
    read = {"step_batch": CODEC.read_step_batch, "priorities": CODEC.read_priorities}[kind]

    def receive():
        buffers = Buffers()
        return weakref.ref(buffers), read(data)

    gc.disable()  # a cycle through the frames would wait for the collector
    try:
        alive, refusal_ = receive()
        assert isinstance(refusal_, DecodeError) and refusal_.reason == expected
        assert alive() is None
    finally:
        gc.enable()
