"""replay.shards = 2 over real Zenoh sessions (the hosted roles of backend ray, in this process, without Ray)."""

from __future__ import annotations

import time

import pytest

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.hosted import HostedLearner, HostedReplay, HostedWorker

pytestmark = [pytest.mark.zenoh, pytest.mark.slow]


def _until(condition, timeout_s: float = 60.0) -> bool:
    """Poll `condition` until it holds (True) or `timeout_s` passes (False): a liveness wait, not a timing check."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_two_shards_over_zenoh_take_their_workers_serve_the_learner_and_get_their_priorities():
    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", [
        "backend=ray", "metrics.enabled=false", "train.workers=2", "replay.shards=2", "replay.min_size=16",
        "learner.batch_size=16",
    ])
    replays = [HostedReplay(cfg, k, connect=[]) for k in range(2)]
    endpoints = [e for r in replays for e in r.endpoints]
    learner = HostedLearner(cfg, 0, connect=endpoints)
    workers = [HostedWorker(cfg, w, connect=[*endpoints, *learner.endpoints]) for w in range(2)]
    try:
        for worker in workers:
            assert worker.connect()
            worker.start()
            for _ in range(12):
                worker.step()
        shards = [r.role for r in replays]
        assert _until(lambda: all(s.stats()["messages"] == w.role.messages_sent for s, w in zip(shards, workers)))
        assert [s.workers for s in shards] == [[0], [1]] and all(s.stats()["dropped"] == {} for s in shards)
        assert _until(lambda: learner.update() is not None)
        assert _until(lambda: all(s.stats()["priority_updates"] >= 1 for s in shards))  # both held sampled items
        assert all(s.stats()["samples_served"] >= 1 for s in shards)
    finally:
        for role in (*workers, learner, *replays):
            role.close()
