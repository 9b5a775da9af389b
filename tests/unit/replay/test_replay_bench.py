"""The replay benchmark runs end to end on a small buffer and reports every figure."""

from __future__ import annotations

from distpatrol.bench.replay import bench_replay


def test_bench_replay_reports_ours_and_the_peer():
    result = bench_replay(capacity=3000, batch_size=16, height=12, width=10, seconds_per_phase=0.05, lakes=4)
    assert result["bench"] == "replay"
    for key in ("insert_per_s", "sample_per_s", "bytes_per_transition"):
        assert result[key] > 0
    peer = result["peer"]
    assert {"name", "version"} <= set(peer)
    if "unavailable" in peer:
        assert result["ratio_vs_peer"] is None
    else:
        assert peer["insert_per_s"] > 0 and peer["sample_per_s"] > 0
        assert set(result["ratio_vs_peer"]) == {"insert", "sample"}
