"""backend ray's wiring of replay shards, checked without Ray: listeners, hosted shards, the driver's view of their stats."""

from __future__ import annotations

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch import hosted
from distpatrol.launch.distributed import accounted
from distpatrol.launch.roles import replay_dir, replay_snapshot_dir, replay_stats
from distpatrol.launch.wiring import plan_listeners

SHARDED = ["train.workers=3", "replay.shards=2"]


def cfg(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, "configs/smoke.yaml", [*SHARDED, *overrides])


def test_replay_shard_k_listens_on_replay_port_plus_k_or_on_a_free_port():
    fixed = cfg("backend=ray", "transport.replay_port=7000")
    assert [plan_listeners(fixed, "replay", "10.0.0.1", ident=k).bind for k in (0, 1)] == [
        ("tcp/127.0.0.1:7000",), ("tcp/127.0.0.1:7001",)
    ]
    free = cfg("backend=ray")
    assert plan_listeners(free, "replay", "10.0.0.1", ident=1, find_port=lambda host: 5555).bind == ("tcp/127.0.0.1:5555",)


def test_a_hosted_replay_shard_takes_its_workers_on_its_own_keys():
    c = cfg("metrics.enabled=false", "transport.kind=loopback")
    replay = hosted.HostedReplay(c, 1, connect=[])
    try:
        assert replay.role.workers == [1] and replay.role.keys.sample == "distpatrol/smoke/replay/1/sample"
    finally:
        replay.close()


def test_the_driver_sums_the_shards_counters_and_keeps_each_shards():
    a = {"size": 10, "messages": 4, "gaps": 1, "restored_messages": 0, "restored_gaps": 0, "pid": 11,
         "ingest_per_s": 2.5, "dropped": {"duplicate": 1}}
    b = {"size": 5, "messages": 3, "gaps": 0, "restored_messages": 2, "restored_gaps": 0, "pid": 12,
         "ingest_per_s": 1.0, "dropped": {"duplicate": 2, "malformed": 1}}
    assert replay_stats([a]) is a
    both = replay_stats([a, b])
    assert both["shards"] == [a, b] and "pid" not in both
    assert (both["size"], both["messages"], both["ingest_per_s"]) == (15, 7, 3.5)
    assert both["dropped"] == {"duplicate": 3, "malformed": 1}
    assert accounted(both) == accounted(a) + accounted(b)
    assert replay_stats([a, None])["size"] == 10  # a shard not polled yet counts nothing


def test_each_shard_snapshots_in_its_own_folder(tmp_path):
    checkpoint = tmp_path / "checkpoints" / "final"
    assert replay_snapshot_dir(checkpoint) == tmp_path / "replay" / "final"
    assert replay_snapshot_dir(checkpoint, 1, 2) == tmp_path / "replay" / "shard_1" / "final"
    assert replay_dir(tmp_path, 0, 2) == tmp_path / "replay" / "shard_0"
