"""Prometheus endpoints of the roles: names, units, labels, histograms, build info, and a port freed on close."""

from __future__ import annotations

import json
import socket
import urllib.request

import pytest

from distpatrol.metrics.exporter import (
    METRICS,
    MetricsServer,
    series_names,
    write_targets,
)
from distpatrol.metrics.histogram import Histogram


def _scrape(port: int) -> str:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as reply:
        return reply.read().decode()


def test_stats_become_distpatrol_metrics_read_at_scrape_time(tmp_path):
    stats = {"env_steps": 3, "epsilon": 0.5, "dropped": {"shape": 2}, "unknown_key": 1}
    server = MetricsServer("worker", "1", lambda: stats)
    try:
        text = _scrape(server.port)
        assert 'distpatrol_env_steps_total{id="1",role="worker"} 3.0' in text
        assert 'distpatrol_epsilon{id="1",role="worker"} 0.5' in text
        assert 'distpatrol_messages_dropped_total{id="1",reason="shape",role="worker"} 2.0' in text
        assert "distpatrol_process_cpu_seconds_total" in text
        assert "unknown_key" not in text
        stats["env_steps"] = 7
        assert 'distpatrol_env_steps_total{id="1",role="worker"} 7.0' in _scrape(server.port)
        path = write_targets(tmp_path / "targets.json", [server.target])
        assert json.loads(path.read_text()) == [{"targets": [f"127.0.0.1:{server.port}"], "labels": {"role": "worker", "id": "1"}}]
    finally:
        server.close()
    with pytest.raises(ConnectionRefusedError):  # nothing listens any more
        socket.create_connection(("127.0.0.1", server.port), timeout=2)


def test_every_scrape_carries_build_info_with_the_package_version():
    import distpatrol

    server = MetricsServer("driver", "0", dict)
    try:
        text = _scrape(server.port)
    finally:
        server.close()
    assert f'distpatrol_build_info{{id="0",role="driver",version="{distpatrol.__version__}"}} 1.0' in text


def test_a_histogram_snapshot_becomes_cumulative_buckets_sum_and_count():
    histogram = Histogram([0.01, 0.1, 1.0])
    for seconds in (0.005, 0.05, 0.05, 0.5, 3.0):
        histogram.observe(seconds)
    stats = {"update_seconds": histogram.snapshot(), "worker_restarts": 2, "eval_score": 0.75}
    server = MetricsServer("learner", "0", lambda: stats)
    try:
        text = _scrape(server.port)
    finally:
        server.close()
    assert "# TYPE distpatrol_learner_update_seconds histogram" in text
    for le, count in (("0.01", 1), ("0.1", 3), ("1.0", 4), ("+Inf", 5)):
        assert f'distpatrol_learner_update_seconds_bucket{{id="0",le="{le}",role="learner"}} {float(count)}' in text
    assert 'distpatrol_learner_update_seconds_count{id="0",role="learner"} 5.0' in text
    assert 'distpatrol_learner_update_seconds_sum{id="0",role="learner"} 3.605' in text
    assert 'distpatrol_worker_restarts_total{id="0",role="learner"} 2.0' in text
    assert 'distpatrol_evaluation_score{id="0",role="learner"} 0.75' in text


def test_series_names_lists_exactly_what_a_full_stats_dict_exports():
    stats = {key: (Histogram().snapshot() if m.kind == "histogram" else 1) for key, m in METRICS.items()}
    stats["dropped"] = {"shape": 1}
    server = MetricsServer("learner", "0", lambda: stats)
    try:
        text = _scrape(server.port)
    finally:
        server.close()
    scraped = {line.split("{")[0].split(" ")[0] for line in text.splitlines() if line and not line.startswith("#")}
    assert {name for name in scraped if not name.startswith("distpatrol_process_")} == series_names()
    assert all(name.startswith("distpatrol_") for name in scraped)


def test_metric_names_follow_the_prometheus_conventions():
    for key, metric in METRICS.items():
        assert metric.kind in {"counter", "gauge", "histogram"}, key
        assert metric.name == metric.name.lower() and not metric.name.endswith("_total"), key
        assert not metric.name.startswith("distpatrol_"), key  # the prefix is added once, on export
        if key.endswith("_s") or "seconds" in metric.name:
            assert metric.name.endswith("_seconds"), key
    assert len({m.name for m in METRICS.values()}) == len(METRICS)
