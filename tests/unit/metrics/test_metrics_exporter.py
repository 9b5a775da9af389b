"""Prometheus endpoints of the roles: names, units, labels, and a port that is freed on close."""

from __future__ import annotations

import json
import socket
import urllib.request

import pytest

from distpatrol.metrics.exporter import MetricsServer, write_targets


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
