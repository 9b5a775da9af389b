"""The replay service's ingest: the one place where duplicates, gaps and batches on another worker's key are judged."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from distpatrol.config.schema import ReplayConfig
from distpatrol.replay import ReplayBuffer
from distpatrol.replay.service import ReplayService
from distpatrol.testing.replay_batches import StateShape, random_step_batch
from distpatrol.transport.codec import Codec, Limits
from distpatrol.transport.keys import Keys

SHAPE = StateShape(n_agents=2, height=9, width=9, trail_length=3)
KEYS = Keys("service")


@pytest.fixture
def service() -> ReplayService:
    buffer = ReplayBuffer(ReplayConfig(capacity=500, min_size=1), n_agents=2, height=9, width=9, trail_length=3, gamma=0.9)
    return ReplayService(buffer, Codec(Limits(n_agents=2, height=9, width=9, trail_length=3)), KEYS)


def frame(service: ReplayService, worker: int, seq: int, seed: int = 0, **changes) -> bytes:
    batch = random_step_batch(np.random.default_rng(seed), SHAPE, worker, seq, np.arange(3))
    state = dataclasses.replace(batch.state, trail=np.maximum(batch.state.trail, 0))  # every waypoint on the map
    return service.codec.encode_step_batch(dataclasses.replace(batch, state=state, **changes))


def test_batches_in_order_are_taken_and_a_replayed_one_is_a_duplicate(service):
    for seq in range(4):
        service.ingest(KEYS.transitions(0), frame(service, 0, seq, seed=seq))
    inserted = service.buffer.inserted
    assert service.ingest(KEYS.transitions(0), frame(service, 0, 2)) == 0
    assert service.stats()["dropped"] == {"duplicate": 1} and service.messages == 4
    assert service.buffer.inserted == inserted and service.buffer.next_seq == {0: 4}


def test_a_gap_is_counted_and_a_restarted_worker_is_taken_from_seq_0(service):
    service.ingest(KEYS.transitions(0), frame(service, 0, 0))
    service.ingest(KEYS.transitions(0), frame(service, 0, 3))  # 1 and 2 lost
    service.ingest(KEYS.transitions(0), frame(service, 0, 0, seed=1))  # restarted
    assert service.messages == 3 and service.buffer.gaps == 2 and service.stats()["dropped"] == {}


@pytest.mark.parametrize("key", [KEYS.transitions(1), KEYS.priorities, "elsewhere/transitions/0"])
def test_a_batch_on_a_key_that_is_not_its_workers_is_refused(service, key):
    assert service.ingest(key, frame(service, 0, 0)) == 0
    assert service.stats()["dropped"] == {"worker": 1} and len(service.buffer) == 0


def test_a_faulty_frame_is_counted_by_the_codecs_reason_before_its_sequence_is_judged(service):
    service.ingest(KEYS.transitions(0), frame(service, 0, 0))
    rewards = np.full((3, 2), np.nan, np.float32)
    service.ingest(KEYS.transitions(0), frame(service, 0, 0, rewards=rewards))  # a replay, refused for its values
    service.ingest(KEYS.transitions(0), b"junk")
    assert service.stats()["dropped"] == {"non_finite": 1, "malformed": 1} and service.buffer.next_seq == {0: 1}


def test_bad_priority_updates_are_counted_and_good_ones_applied(service):
    for seq in range(3):
        service.ingest(KEYS.transitions(0), frame(service, 0, seq, seed=seq))
    sample = service.buffer.sample(4, beta=0.4)
    codec, info = service.codec, sample.info
    assert service.apply_priorities(KEYS.priorities, codec.encode_priorities(info.index, info.generation, np.ones(4))) == 4
    assert service.apply_priorities(KEYS.priorities, codec.encode_priorities(info.index, info.generation, -np.ones(4))) == 0
    assert service.apply_priorities(KEYS.priorities, b"") == 0
    assert service.stats()["dropped"] == {"value": 1, "malformed": 1} and service.priority_updates == 1
