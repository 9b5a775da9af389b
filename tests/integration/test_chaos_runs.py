"""The short versions of the chaos scenarios on a real 2-CPU Ray over real Zenoh: a slow consumer and a soak."""

from __future__ import annotations

import json

import pytest

from distpatrol.chaos.slow_consumer import chaos_slow_consumer
from distpatrol.chaos.soak import chaos_soak
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig

pytest.importorskip("ray")
pytestmark = [pytest.mark.ray, pytest.mark.zenoh, pytest.mark.slow]


def smoke(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, "configs/smoke.yaml", ["backend=ray", "train.episodes=100000", *overrides])


def test_a_slowed_replay_service_holds_the_workers_back_drops_nothing_and_recovers(tmp_path):
    result = chaos_slow_consumer(smoke(), tmp_path, warm_up_s=8.0, throttle_s=8.0, after_s=14.0, delay_s=0.1)
    rates = result["ingest_per_s"]
    assert rates["throttled"] < 0.5 * rates["before"], rates  # the throttle bit...
    assert result["recovered"] and rates["after"] > 0.5 * rates["before"], result  # ...and went away
    assert result["dropped_since_throttle"] == {} and result["gaps_since_throttle"] == 0
    assert all(growth < 50 for growth in result["rss_growth_mib"].values()), result


def test_a_soak_polls_every_process_and_judges_it(tmp_path):
    result = chaos_soak(smoke("replay.capacity=300", "replay.min_size=32"), tmp_path, minutes=0.4, every_s=2.0)
    assert result["replay_full_at_s"] is not None and result["polls_after_full"] >= 2
    assert set(result["roles"]) == {"driver", "replay", "learner", "worker0"}
    for facts in result["roles"].values():
        assert facts["rss_mib_when_full"] > 50 and facts["threads"] and facts["fds"]
        assert 0 < facts["max_series"] < 5000
    rows = json.loads((tmp_path / "soak.json").read_text())["rows"]
    assert 0 < rows[-1]["replay_size"] <= 300 and all(row["learner"]["series"] for row in rows)
