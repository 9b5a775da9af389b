"""replay.shards = 2 over the loopback transport: workers write to shard w % 2, the learner samples both, priorities go home."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.config.errors import ConfigError
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.roles import env_facts, make_env_actor, make_keys, make_learner_actor, make_replay_service
from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport

OVERRIDES = ["replay.min_size=32", "learner.batch_size=16", "train.workers=3", "replay.shards=2"]


@pytest.fixture
def cfg():
    return load_config(ExperimentConfig, "configs/smoke.yaml", OVERRIDES)


def _roles(cfg):
    bus, facts = LoopbackBus(), env_facts(cfg)
    transports = [LoopbackTransport(bus) for _ in range(cfg.replay.shards)]
    services = [make_replay_service(cfg, transports[k], facts=facts, shard=k) for k in range(cfg.replay.shards)]
    learner = make_learner_actor(cfg, LoopbackTransport(bus), prefetch=0, facts=facts)
    actors = [make_env_actor(cfg, w, LoopbackTransport(bus), facts=facts) for w in range(cfg.train.workers)]
    for actor in actors:
        actor.start()
    return transports, services, learner, actors


def test_each_worker_writes_to_its_shard_only(cfg):
    _, services, _, actors = _roles(cfg)
    for _ in range(20):
        for actor in actors:
            actor.step()
    assert [s.workers for s in services] == [[0, 2], [1]]
    for service in services:
        stats = service.stats()
        assert stats["messages"] == sum(actors[w].messages_sent for w in service.workers) > 0
        assert sorted(service.buffer.next_seq) == service.workers and stats["dropped"] == {}


def test_the_learner_samples_every_shard_and_sends_each_priority_to_the_shard_holding_the_item(cfg):
    _, services, learner, actors = _roles(cfg)
    for _ in range(30):
        for actor in actors:
            actor.step()
    trees = [service.buffer.sampler.tree for service in services]
    before = [tree.leaves.copy() for tree in trees]
    drawn = learner._request()
    assert drawn is not None
    sample, shard = drawn
    assert len(shard) == cfg.learner.batch_size and set(shard.tolist()) == {0, 1}  # both shards hold mass
    learner.train_on(sample, shard)
    for k, (service, tree) in enumerate(zip(services, trees)):
        changed = np.flatnonzero(tree.leaves != before[k])
        assert set(changed.tolist()) <= set(sample.info.index[shard == k].tolist())
        assert service.stats()["priority_updates"] == 1 and service.stats()["samples_served"] == 1
    assert learner.update() is not None and learner.learner.updates == 2


def test_a_shard_that_does_not_answer_sits_out_while_the_other_keeps_serving(cfg):
    transports, services, learner, actors = _roles(cfg)
    for _ in range(30):
        for actor in actors:
            actor.step()
    transports[1].close()  # shard 1 is gone: its requests get no reply
    for _ in range(3):
        sample, shard = learner._request()
        assert (shard == 0).all() and len(shard) == cfg.learner.batch_size
    assert learner.stats()["dropped"]["timeout"] == 3 and learner.stats()["replay_unreachable_s"] == 0.0
    assert services[0].stats()["samples_served"] == 3


def test_shards_must_not_outnumber_the_workers():
    with pytest.raises(ConfigError, match="replay.shards"):
        load_config(ExperimentConfig, "configs/smoke.yaml", ["train.workers=1", "replay.shards=2"])
    with pytest.raises(ConfigError, match="replay.shards"):
        load_config(ExperimentConfig, "configs/smoke.yaml", ["replay.shards=0"])


def test_a_bad_status_request_is_counted_and_answered_as_an_empty_shard(cfg):
    _, services, learner, _ = _roles(cfg)
    _, status = learner.codec.decode_status(services[0].serve_status(b"junk"))
    assert (status.size, status.mass, status.ready) == (0, 0.0, False)
    assert services[0].stats()["dropped"] == {"malformed": 1}


def test_each_shard_shares_its_own_credits_among_its_own_workers():
    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", [
        *OVERRIDES, "replay.samples_per_insert=1.0", "replay.error_buffer=64", "replay.min_size=16",
    ])
    transports, services, _, actors = _roles(cfg)
    keys = make_keys(cfg).replay_shards(2)
    headroom = cfg.replay.min_size + cfg.replay.error_buffer / cfg.replay.samples_per_insert
    LoopbackTransport(transports[0].bus).publisher(keys[1].credits).put(services[1].credits())
    assert [a.gate.share for a in actors] == [None, headroom, None]  # shard 1's only worker
    LoopbackTransport(transports[0].bus).publisher(keys[0].credits).put(services[0].credits())
    assert [a.gate.share for a in actors] == [headroom / 2, headroom, headroom / 2]  # shard 0 splits among 0 and 2
    for _ in range(3):
        for actor in actors:
            actor.step()
    for service in services:  # each limiter counts its own shard's inserts
        assert service.buffer.limiter.inserted == service.stats()["ingested"] > 0
