"""The short versions of the chaos scenarios on a real 2-CPU Ray over real Zenoh: role kills, a slow consumer, a soak."""

from __future__ import annotations

import json

import pytest

from distpatrol.chaos.role_kill import chaos_role_kill
from distpatrol.chaos.slow_consumer import chaos_slow_consumer
from distpatrol.chaos.soak import chaos_soak
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig

pytest.importorskip("ray")
pytestmark = [pytest.mark.ray, pytest.mark.zenoh, pytest.mark.slow]


def smoke(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, "configs/smoke.yaml", ["backend=ray", "train.episodes=100000", *overrides])


@pytest.mark.long  # over a minute: after the default run (make test-long)
def test_a_slowed_replay_service_holds_the_workers_back_drops_nothing_and_recovers(tmp_path):
    result = chaos_slow_consumer(smoke(), tmp_path, warm_up_s=6.0, throttle_s=6.0, after_s=12.0, delay_s=0.1)
    rates = result["ingest_per_s"]
    assert rates["throttled"] < 0.5 * rates["before"], rates  # the throttle bit...
    assert result["recovered"] and rates["after"] > 0.5 * rates["before"], result  # ...and went away
    assert result["dropped_since_throttle"] == {} and result["gaps_since_throttle"] == 0
    assert all(growth < 50 for growth in result["rss_growth_mib"].values()), result


@pytest.mark.long  # a minute or more on a slow day: after the default run (make test-long)
def test_a_soak_polls_every_process_and_judges_it(tmp_path):
    result = chaos_soak(smoke("replay.capacity=300", "replay.min_size=32"), tmp_path, minutes=0.3, every_s=2.0)
    assert result["replay_full_at_s"] is not None and result["polls_after_full"] >= 2
    assert set(result["roles"]) == {"driver", "replay", "learner", "worker0"}
    for facts in result["roles"].values():
        assert facts["rss_mib_when_full"] > 50 and facts["threads"] and facts["fds"]
        assert 0 < facts["max_series"] < 5000
    rows = json.loads((tmp_path / "soak.json").read_text())["rows"]
    assert 0 < rows[-1]["replay_size"] <= 300 and all(row["learner"]["series"] for row in rows)


@pytest.mark.long  # two minutes on a slow day: after the default run (make test-long)
def test_a_killed_replay_service_comes_back_from_its_snapshot_and_every_message_is_accounted_for(tmp_path):
    result = chaos_role_kill(smoke(), tmp_path, role="replay", kill_at_s=8.0, after_s=16.0, snapshot_every_s=3.0)
    assert result["back_s"] is not None and result["replay_size"]["restored"] > 0, result
    updates = result["learner_updates"]
    assert result["learner_resumed_s"] is not None and updates["at_end"] > updates["after_restart"] > 0, result
    assert result["accounted_exactly"], result
    assert result["duplicates"] == 0 and result["messages_lost"] > 0, result
    assert result["within_budgets"] and result["passed"], result


@pytest.mark.long  # two minutes on a slow day: after the default run (make test-long)
def test_a_killed_replay_shard_comes_back_while_the_other_keeps_serving(tmp_path):
    cfg = smoke("train.workers=2", "replay.shards=2", "ray.replay_cpus=0.125")
    # five actors on two cores: the restarted shard may take 20 s to answer, and the run must go on past that
    result = chaos_role_kill(cfg, tmp_path, role="replay", kill_at_s=8.0, after_s=40.0, snapshot_every_s=3.0)
    assert result["back_s"] is not None and result["learner_updates_while_down"] > 0, result
    assert result["accounted_exactly"] and result["duplicates"] == 0, result
    assert result["within_budgets"] and result["passed"], result


@pytest.mark.long  # a minute or more on a slow day: after the default run (make test-long)
def test_a_killed_learner_comes_back_the_workers_act_meanwhile_and_take_its_weights(tmp_path):
    # with the rate limiter on: the workers keep acting while the learner is gone
    cfg = smoke("train.checkpoint_every=100", "replay.samples_per_insert=1.0", "replay.error_buffer=64",
                "replay.learner_timeout_s=1.0")
    result = chaos_role_kill(cfg, tmp_path, role="learner", kill_at_s=10.0, after_s=24.0)
    updates = result["learner_updates"]
    # it comes back from the newest checkpoint before the kill (not from scratch: that many updates take seconds);
    # before_kill is the driver's last poll, which the checkpoint written after it may pass by a few updates
    assert result["checkpoint_at_kill"] is not None and updates["checkpoint"] > 0, result
    assert result["back_s"] is not None and updates["after_restart"] >= updates["checkpoint"], result
    assert updates["at_end"] > updates["after_restart"], result
    assert result["within_budgets"] and result["accounted_exactly"] and result["passed"], result
    rates = result["env_steps_per_s"]
    assert rates["while_down"] > 0.5 * rates["before_kill"] > 0, result
