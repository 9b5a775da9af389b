"""backend ray with transport.host and metrics.host auto: each role binds on its own node and the driver wires what they report."""

from __future__ import annotations

import io
import json
import re

import pytest

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.distributed import train_distributed

ray = pytest.importorskip("ray")
pytestmark = [pytest.mark.ray, pytest.mark.zenoh, pytest.mark.slow]


def test_a_run_with_host_auto_wires_the_roles_from_their_reports(tmp_path, non_loopback_listeners):
    from distpatrol.launch.ray_backend import start_ray, stop_ray

    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", [
        "backend=ray", "replay.min_size=16", "learner.batch_size=16", "train.episodes=4", "train.eval_every=1000",
        "transport.host=auto", "metrics.host=auto",
    ])
    exposed = non_loopback_listeners()
    beyond: list = []
    started = start_ray(cfg, tmp_path / "ray")  # embedded: its node address is 127.0.0.1
    try:
        log = io.StringIO()
        train_distributed(cfg, tmp_path / "run", log=log, on_status=lambda *_: beyond.extend(non_loopback_listeners() - exposed))
    finally:
        stop_ray(started)
    assert not beyond, f"a role listened beyond the node's address: {beyond}"
    listening = dict(re.findall(r"\[train\] (replay|learner) on node 127\.0\.0\.1 listens on (tcp/127\.0\.0\.1:\d+)", log.getvalue()))
    assert set(listening) == {"replay", "learner"} and len(set(listening.values())) == 2, log.getvalue()
    roles = json.loads((tmp_path / "run" / "train_log.json").read_text())["roles"]
    sent = sum(w["messages_sent"] for w in roles["workers"])
    assert sent > 0 and roles["replay"]["messages"] == sent and roles["replay"]["gaps"] == 0
    assert roles["learner"]["updates"] > 0 and all(w["weights_applied"] >= 1 for w in roles["workers"])
    targets = json.loads((tmp_path / "run" / "prometheus_targets.json").read_text())
    assert sorted(t["labels"]["role"] for t in targets) == ["driver", "learner", "replay", "worker"]
    assert all(t["targets"][0].startswith("127.0.0.1:") for t in targets)  # metrics.host auto: the node's address
