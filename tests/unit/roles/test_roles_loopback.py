"""The three roles over the loopback transport: strict ingest, duplicates, samples, priorities, weights."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.roles import env_facts, make_codec, make_env_actor, make_keys, make_learner_actor, make_replay_service
from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport


@pytest.fixture
def cfg():
    return load_config(ExperimentConfig, "configs/smoke.yaml", ["replay.min_size=32", "learner.batch_size=16"])


@pytest.fixture
def bus():
    return LoopbackBus()


def _roles(cfg, bus, workers=1):
    facts = env_facts(cfg)
    service = make_replay_service(cfg, LoopbackTransport(bus), facts=facts)
    learner = make_learner_actor(cfg, LoopbackTransport(bus), prefetch=0, facts=facts)
    actors = [make_env_actor(cfg, w, LoopbackTransport(bus), facts=facts) for w in range(workers)]
    return service, learner, actors


def test_transitions_flow_and_counters_agree(cfg, bus):
    service, learner, (actor,) = _roles(cfg, bus)
    actor.start()
    for _ in range(30):
        actor.step()
    stats = service.stats()
    assert stats["messages"] == actor.messages_sent
    assert stats["gaps"] == 0 and stats["dropped"] == {}
    assert stats["ingested"] == stats["size"] > 0


def test_bad_messages_are_dropped_by_reason_and_valid_ones_keep_flowing(cfg, bus):
    service, _, (actor,) = _roles(cfg, bus)
    keys = make_keys(cfg)
    evil = LoopbackTransport(bus).publisher(keys.transitions(9))
    actor.start()
    for i in range(10):
        actor.step()
        evil.put(b"\x00garbage" * i)
    good = make_codec(cfg, env_facts(cfg)).encode_step_batch(actor.worker._first_batch(np.arange(1)))
    evil.put(good[: len(good) // 2])
    evil.put(b"\x81" * (int(cfg.transport.max_message_mb * 2**20) + 1))
    stats = service.stats()
    assert stats["messages"] == actor.messages_sent
    assert sum(stats["dropped"].values()) == 12
    assert {"oversized"} <= set(stats["dropped"])


def _two_steps_sent(cfg, bus):
    """(service, actor, keys, what the actor sent) after a worker's first two steps into a replay service."""
    service, _, (actor,) = _roles(cfg, bus)
    sent = []
    keys = make_keys(cfg)
    LoopbackTransport(bus).subscribe(keys.transitions(0), lambda key, payload: sent.append(payload))
    actor.start()
    actor.step()
    actor.step()
    return service, actor, keys, sent


def test_a_replayed_message_counts_as_a_duplicate(cfg, bus):
    service, _, keys, sent = _two_steps_sent(cfg, bus)
    LoopbackTransport(bus).publisher(keys.transitions(0)).put(sent[1])
    assert service.stats()["dropped"] == {"duplicate": 1}
    assert service.buffer.gaps == 0


def test_a_replayed_misrouted_or_faulty_message_is_refused_and_counted_once(cfg, bus):
    service, actor, keys, sent = _two_steps_sent(cfg, bus)
    batch = service.codec.decode_step_batch(sent[1])
    rewards = batch.rewards.copy()
    rewards[0] = np.nan
    bad = service.codec.encode_step_batch(dataclasses.replace(batch, rewards=rewards))
    LoopbackTransport(bus).publisher(keys.transitions(0)).put(sent[1])  # replayed
    LoopbackTransport(bus).publisher(keys.transitions(1)).put(sent[1])  # worker 0's batch on worker 1's key
    LoopbackTransport(bus).publisher(keys.transitions(0)).put(bad)  # replayed too, but its arrays refuse it first
    assert service.stats()["dropped"] == {"duplicate": 1, "worker": 1, "non_finite": 1}
    actor.step()
    assert service.stats()["messages"] == actor.messages_sent


def test_the_worker_of_each_key_is_kept_for_a_bounded_number_of_keys_and_parsed_past_it(cfg, bus, monkeypatch):
    from distpatrol.replay import service as service_module

    monkeypatch.setattr(service_module, "_KNOWN_KEYS", 3)
    service, actor, keys, sent = _two_steps_sent(cfg, bus)
    for worker in range(1, 6):  # worker 0's batch on five other workers' keys: two of them past the bound
        LoopbackTransport(bus).publisher(keys.transitions(worker)).put(sent[-1])
    actor.step()
    assert service.stats()["dropped"] == {"worker": 5} and service.stats()["messages"] == actor.messages_sent
    assert service._key_workers == {keys.transitions(w): w for w in range(3)}


def test_learner_trains_on_served_samples_and_workers_take_only_newer_weights(cfg, bus):
    service, learner, (actor,) = _roles(cfg, bus)
    learner.publish_weights()
    actor.start()
    assert actor.worker.version == 1
    assert learner.update() is None  # below min_size: "not yet"
    assert service.not_ready == 1
    while len(service.buffer) < cfg.replay.min_size:
        actor.step()
    for _ in range(cfg.train.weights_every):
        assert learner.update() is not None
    assert service.priority_updates == cfg.train.weights_every
    actor.step()
    assert actor.worker.version == 2 and actor.weights_applied == 2
    old = learner.codec.encode_weights(learner.learner.get_weights(), "qnet")  # version 3, not published
    learner.publish_weights()  # version 4
    LoopbackTransport(bus).publisher(make_keys(cfg).params("qnet")).put(old)
    actor.step()
    assert actor.worker.version == 4
    assert np.isfinite(learner.stats()["sample_age"])


def test_a_learner_restarted_without_a_checkpoint_numbers_its_weights_on_and_the_workers_take_them(cfg, bus):
    service, learner, (actor,) = _roles(cfg, bus)
    for _ in range(3):
        learner.publish_weights()
    actor.start()
    assert actor.worker.version == 3
    applied = actor.weights_applied
    restarted = make_learner_actor(cfg, LoopbackTransport(bus), prefetch=0, facts=env_facts(cfg))  # fresh: version 0
    restarted.publish_weights()
    actor.step()
    assert actor.worker.version == 3  # an older version: ignored
    restarted.continue_versions(3)  # what the driver does for a learner restarted with no checkpoint
    restarted.publish_weights()
    actor.step()
    assert actor.worker.version == 4 and actor.weights_applied == applied + 1


def _settled(read, timeout: float = 20.0, still_s: float = 0.5):
    """The value of `read()` once it stops changing for `still_s` (or at `timeout`)."""
    deadline, last = time.monotonic() + timeout, None
    while time.monotonic() < deadline:
        value = read()
        if value == last:
            return value
        last = value
        time.sleep(still_s)
    return last


def test_workers_hold_their_steps_on_the_replay_credits_and_go_on_when_the_learner_samples(bus):
    cfg = load_config(
        ExperimentConfig, "configs/smoke.yaml",
        ["train.workers=2", "replay.samples_per_insert=1.0", "replay.error_buffer=64", "replay.min_size=16",
         "learner.batch_size=16"],
    )
    service, learner, actors = _roles(cfg, bus, workers=2)
    threads = [threading.Thread(target=role.run, daemon=True) for role in (service, *actors)]
    for thread in threads:
        thread.start()
    try:
        held = _settled(lambda: service.stats()["ingested"])
        # nothing is sampled: the workers stop once inserts lead the samples by the error buffer
        step = cfg.env.batch * cfg.env.n_agents
        limit = cfg.replay.min_size + cfg.replay.error_buffer
        assert limit <= held <= limit + 2 * step, (held, limit)
        assert service.buffer.limiter.headroom() <= 2 * step
        assert all(thread.is_alive() for thread in threads), "the roles should be waiting, not finished"
        assert all(a.stats()["credit_wait_s"] > 0 for a in actors)
        # the learner samples: the credits let the workers go on by as much, and no further
        for _ in range(4):
            assert learner.update() is not None
        sampled = 4 * cfg.learner.batch_size
        more = _settled(lambda: service.stats()["ingested"])
        assert limit + sampled <= more <= limit + sampled + 2 * step, (more, limit + sampled)
        assert service.stats()["credits_published"] >= 2 and service.stats()["dropped"] == {}
    finally:
        for role in (*actors, service):
            role.stop()
        for thread in threads:
            thread.join(timeout=10)
    assert not any(thread.is_alive() for thread in threads)


def test_workers_keep_acting_while_the_learner_is_gone_and_hold_again_once_it_samples(bus):
    cfg = load_config(
        ExperimentConfig, "configs/smoke.yaml",
        ["train.workers=2", "replay.samples_per_insert=1.0", "replay.error_buffer=64", "replay.min_size=16",
         "learner.batch_size=16", "replay.learner_timeout_s=0.3"],
    )
    service, learner, actors = _roles(cfg, bus, workers=2)
    threads = [threading.Thread(target=role.run, daemon=True) for role in (service, *actors)]
    for thread in threads:
        thread.start()
    step = cfg.env.batch * cfg.env.n_agents
    limit = cfg.replay.min_size + cfg.replay.error_buffer
    limiter = service.buffer.limiter
    try:
        # a learner that never sampled is not gone: the workers wait for its first sample
        held = _settled(lambda: service.stats()["ingested"], still_s=0.8)
        assert held <= limit + 2 * step and service.stats()["learner_absences"] == 0
        assert learner.update() is not None  # it samples, then goes quiet past the timeout
        deadline = time.monotonic() + 30
        while service.stats()["ingested"] < limit + 16 + 20 * step and time.monotonic() < deadline:
            time.sleep(0.05)
        stats = service.stats()
        assert stats["ingested"] >= limit + 16 + 20 * step, stats
        assert stats["learner_absences"] == 1 and stats["excused"] > 0
        # it is back, sampling every 0.1 s: the ratio holds once more, leaving out what was inserted while it was gone
        excused = None
        for _ in range(20):
            learner.update()
            with service.lock:
                lead = limiter.inserted - limiter.excused - cfg.replay.min_size - limiter.sampled
                assert not limiter.excusing and lead <= cfg.replay.error_buffer + 2 * step, lead
                excused = limiter.excused if excused is None else excused
            time.sleep(0.1)
        final = service.stats()
        assert final["learner_absences"] == 1 and final["excused"] == excused, (final, excused)
        assert final["dropped"] == {}
    finally:
        for role in (*actors, service):
            role.stop()
        for thread in threads:
            thread.join(timeout=10)
    assert not any(thread.is_alive() for thread in threads)
