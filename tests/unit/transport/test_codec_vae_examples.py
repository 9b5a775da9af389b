"""The vae_examples message: round trips and one rejection per fault, as the other messages' tests."""

from __future__ import annotations

import dataclasses

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from distpatrol.transport.codec import (
    REASONS,
    SCHEMA_VERSION,
    Codec,
    DecodeError,
    Limits,
)

H, W = 5, 7
LIMITS = Limits(n_agents=2, height=H, width=W, trail_length=3, max_lakes=4, max_message_bytes=1 << 16)
CODEC = Codec(LIMITS)


def examples(rows: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.random((rows, H, W)) < 0.3, rng.random((rows, H, W), dtype=np.float32), rng.random((rows, H, W), dtype=np.float32)


def reason(data: bytes) -> str:
    with pytest.raises(DecodeError) as info:
        CODEC.decode_vae_examples(data)
    assert info.value.reason in REASONS
    return info.value.reason


def edit(data: bytes, change) -> bytes:
    msg = msgpack.unpackb(data)
    change(msg)
    return msgpack.packb(msg)


unit = hnp.arrays(np.float32, st.tuples(st.just(1), st.just(H), st.just(W)), elements=st.floats(0.0, 1.0, width=32))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rows=st.integers(1, LIMITS.max_lakes), worker=st.integers(0, 2**63 - 1), samples=unit, truth=unit, seed=st.integers(0, 99))
def test_round_trip_is_bit_exact_and_read_only(rows, worker, samples, truth, seed):
    visited = np.random.default_rng(seed).random((rows, H, W)) < 0.5
    samples, truth = np.repeat(samples, rows, axis=0), np.repeat(truth, rows, axis=0)
    got = CODEC.decode_vae_examples(CODEC.encode_vae_examples(worker, visited, samples, truth))
    assert got.worker == worker
    for sent, back in ((visited, got.visited), (samples, got.samples), (truth, got.truth)):
        assert back.dtype == sent.dtype and back.shape == sent.shape and back.tobytes() == sent.tobytes()
        assert not back.flags.writeable


def test_float64_maps_travel_as_float32():
    visited, samples, truth = examples()
    got = CODEC.decode_vae_examples(CODEC.encode_vae_examples(0, visited, samples.astype(np.float64), truth))
    assert got.samples.dtype == np.float32 and np.array_equal(got.samples, samples)


def test_values_outside_zero_one_and_non_finite_ones_are_rejected():
    visited, samples, truth = examples()
    for bad, expected in ((1.5, "value"), (-0.1, "value"), (np.nan, "non_finite"), (np.inf, "non_finite")):
        wrong_samples, wrong_truth = samples.copy(), truth.copy()
        wrong_samples[1, 2, 3] = wrong_truth[2, 4, 6] = bad
        assert reason(CODEC.encode_vae_examples(0, visited, wrong_samples, truth)) == expected
        assert reason(CODEC.encode_vae_examples(0, visited, samples, wrong_truth)) == expected
    assert reason(edit(CODEC.encode_vae_examples(0, visited, samples, truth),
                       lambda m: m["visited"].update(b=b"\x02" + m["visited"]["b"][1:]))) == "value"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda m: m.update(v=SCHEMA_VERSION + 1), "version"),
        (lambda m: m.update(k="credits"), "kind"),
        (lambda m: m.pop("truth"), "keys"),
        (lambda m: m.update(extra=1), "keys"),
        (lambda m: m["samples"].update(x=0), "keys"),
        (lambda m: m.update(worker=-1), "value"),
        (lambda m: m.update(worker="0"), "value"),
        (lambda m: m["samples"].update(d="<f8"), "dtype"),
        (lambda m: m["truth"].update(d="|u1"), "dtype"),
        (lambda m: m["visited"].update(d="|u1"), "dtype"),
        (lambda m: m["visited"].update(s=[3, H, W + 1]), "shape"),
        (lambda m: m["truth"].update(s=[2, H, W]), "shape"),
        (lambda m: m["samples"].update(b=m["samples"]["b"][:-4]), "shape"),
        (lambda m: m["samples"].update(b="text"), "malformed"),
    ],
)
def test_field_rejections(change, expected):
    assert reason(edit(CODEC.encode_vae_examples(0, *examples()), change)) == expected


def test_size_limits():
    assert reason(CODEC.encode_vae_examples(0, *examples(rows=LIMITS.max_lakes + 1))) == "shape"
    assert reason(CODEC.encode_vae_examples(0, *(a[:0] for a in examples()))) == "shape"
    small = Codec(dataclasses.replace(LIMITS, max_message_bytes=200))
    with pytest.raises(DecodeError) as info:
        small.decode_vae_examples(CODEC.encode_vae_examples(0, *examples()))
    assert info.value.reason == "oversized"
    other_map = Codec(dataclasses.replace(LIMITS, width=W + 1))
    with pytest.raises(DecodeError) as info:
        other_map.decode_vae_examples(CODEC.encode_vae_examples(0, *examples()))
    assert info.value.reason == "shape"


def test_other_kinds_are_not_taken_for_examples():
    assert reason(CODEC.encode_credits(1, np.arange(2))) == "kind"
    assert reason(b"\xc1junk") == "malformed"


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=512))
def test_random_bytes_decode_or_raise_decode_error(data):
    try:
        CODEC.decode_vae_examples(data)
    except DecodeError as error:
        assert error.reason in REASONS


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(at=st.integers(0, 10_000), value=st.integers(0, 255), cut=st.one_of(st.none(), st.integers(0, 10_000)))
def test_mutated_messages_decode_or_raise_decode_error(at, value, cut):
    data = bytearray(CODEC.encode_vae_examples(0, *examples(rows=1)))
    data[at % len(data)] = value
    try:
        CODEC.decode_vae_examples(bytes(data[:cut]))
    except DecodeError as error:
        assert error.reason in REASONS
