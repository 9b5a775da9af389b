"""`bench transport` runs end to end on a tiny set-up and reports every figure."""

from __future__ import annotations

import pytest

from distpatrol.bench.transport import bench_transport

pytestmark = pytest.mark.zenoh


def test_bench_transport_reports_rates_of_both_phases():
    result = bench_transport(seconds=0.6, rounds=3, lakes=2)
    assert set(result) >= {
        "bench", "transitions_per_s", "messages_per_s", "bytes_per_message", "raw_transitions_per_s",
        "raw_messages_per_s", "ratio_vs_raw", "dropped", "gaps", "shared_memory", "seconds", "lakes", "n_agents",
        "map_shape", "cpu_us_per_message", "cores_busy",
    }
    assert result["bench"] == "transport" and result["map_shape"] == [57, 60] and result["rounds"] == 3
    assert result["messages"] > 1 and result["raw_messages"] > 1
    assert result["transitions"] > 0 and result["transitions_per_s"] > 0 and result["raw_messages_per_s"] > 0
    assert result["dropped"] == {} and result["gaps"] == 0
    for phase in ("ingest", "raw"):  # both processes spent CPU on every phase, and took wall time
        cpu = result["cpu_us_per_message"][phase]
        assert cpu["receiver"] > 0 and cpu["publisher"] > 0 and cpu["wall"] > 0, cpu
        assert result["cores_busy"][phase] == pytest.approx((cpu["receiver"] + cpu["publisher"]) / cpu["wall"], abs=0.01)


def test_bench_transport_needs_a_round():
    with pytest.raises(ValueError, match="rounds = 0"):
        bench_transport(rounds=0)
