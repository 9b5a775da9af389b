"""The wire format of sharded replay: a sample's item masses (q) and a shard's status reply, decoded strictly."""

from __future__ import annotations

import dataclasses
import math

import msgpack
import numpy as np
import pytest

from distpatrol.transport.codec import SCHEMA_VERSION, Codec, DecodeError, Limits
from distpatrol.transport.keys import Keys
from distpatrol.types import ReplayStatus, Sample, SampleInfo, StepState

CODEC = Codec(Limits(n_agents=2, height=5, width=5, trail_length=3, max_sample=32))
STATUS = ReplayStatus(mass=12.5, min_q=0.25, size=40, ready=True)


def _reason(data: bytes) -> str:
    with pytest.raises(DecodeError) as error:
        CODEC.decode_status(data)
    return error.value.reason


def _edit(**fields) -> bytes:
    msg = msgpack.unpackb(CODEC.encode_status(STATUS, 4), raw=False)
    msg.update(fields)
    return msgpack.packb({k: v for k, v in msg.items() if v is not _DROP}, use_bin_type=True)


_DROP = object()


def _sample(rows: int) -> Sample:
    state = StepState(
        idleness=np.zeros((rows, 5, 5), np.uint8), estimate=np.zeros((rows, 5, 5), np.uint8),
        positions=np.zeros((rows, 2, 2), np.int16), active=np.ones((rows, 2), bool),
        trail=np.full((rows, 2, 3, 2), -1, np.int16),
    )
    index = np.arange(rows)
    info = SampleInfo(index=index, generation=index, weight=np.ones(rows, np.float32), q=np.linspace(0.5, 2.0, rows))
    return Sample(
        info=info, state=state, next_state=state, agent=index % 2, action=index, reward=np.ones(rows, np.float32),
        discount=np.ones(rows, np.float32), version=index,
    )


def test_status_round_trip_and_an_empty_shard():
    assert CODEC.decode_status(CODEC.encode_status(STATUS, 4)) == (4, STATUS)
    empty = ReplayStatus(mass=0.0, min_q=math.inf, size=0, ready=False)
    assert CODEC.decode_status(CODEC.encode_status(empty, 0)) == (0, empty)


@pytest.mark.parametrize(("fields", "expected"), [
    ({"v": SCHEMA_VERSION - 1}, "version"), ({"k": "sample"}, "kind"), ({"extra": 1}, "keys"), ({"size": _DROP}, "keys"),
    ({"mass": -1.0}, "value"), ({"mass": math.inf}, "value"), ({"mass": math.nan}, "value"), ({"mass": 1}, "value"),
    ({"min_q": 0.0}, "value"), ({"min_q": math.nan}, "value"), ({"min_q": -1.0}, "value"),
    ({"size": -1}, "value"), ({"size": 1.0}, "value"), ({"size": True}, "value"), ({"ready": 1}, "value"),
    ({"id": -1}, "value"),
])
def test_bad_status_fields_are_rejected(fields, expected):
    assert _reason(_edit(**fields)) == expected


def test_a_samples_item_masses_travel_and_must_be_positive_and_finite():
    sample = _sample(rows=4)
    _, decoded = CODEC.decode_sample(CODEC.encode_sample(sample, 1))
    assert decoded.info.q.dtype == np.float64 and np.array_equal(decoded.info.q, sample.info.q)
    for bad, reason in ((0.0, "value"), (-1.0, "value"), (np.nan, "non_finite"), (np.inf, "non_finite")):
        q = sample.info.q.copy()
        q[2] = bad
        data = CODEC.encode_sample(dataclasses.replace(sample, info=dataclasses.replace(sample.info, q=q)), 1)
        with pytest.raises(DecodeError) as error:
            CODEC.decode_sample(data)
        assert error.value.reason == reason


def test_shard_keys_keep_the_one_service_keys_and_name_the_shard():
    keys = Keys("demo")
    assert keys.replay_shards(1) == [keys]
    one, two = keys.replay_shards(2)
    assert (keys.sample, keys.status, keys.priorities, keys.credits) == (
        "distpatrol/demo/replay/sample", "distpatrol/demo/replay/status", "distpatrol/demo/replay/priorities",
        "distpatrol/demo/replay/credits",
    )
    assert (two.sample, two.status, two.priorities, two.credits) == (
        "distpatrol/demo/replay/1/sample", "distpatrol/demo/replay/1/status", "distpatrol/demo/replay/1/priorities",
        "distpatrol/demo/replay/1/credits",
    )
    assert one.transitions(3) == keys.transitions(3) and one.params("qnet") == keys.params("qnet")
    with pytest.raises(ValueError, match="shard"):
        keys.for_shard(-1)
