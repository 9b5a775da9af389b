"""ops/prometheus against real Prometheus: promtool accepts config, rules and our scrapes; a live run is scraped and queried."""

from __future__ import annotations

import json
import math
import shutil
import socket
import subprocess
import time
import urllib.parse
import urllib.request
from pathlib import Path

import pytest
import yaml

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.metrics.exporter import MetricsServer

OPS = Path(__file__).resolve().parents[2] / "ops" / "prometheus"
PROMETHEUS, PROMTOOL = shutil.which("prometheus"), shutil.which("promtool")
needs_promtool = pytest.mark.skipif(PROMTOOL is None, reason="promtool not installed (apt-get install prometheus)")
needs_prometheus = pytest.mark.skipif(PROMETHEUS is None, reason="prometheus not installed (apt-get install prometheus)")

#: The `run` label of the live run: the name of its link under targets/.
RUN = "smoke-live"


def _promtool(*args: str, stdin: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([PROMTOOL, *args], check=False, input=stdin, capture_output=True, timeout=60)


def _output(done: subprocess.CompletedProcess) -> str:
    return (done.stdout + done.stderr).decode()


@needs_promtool
def test_promtool_accepts_the_config_and_the_rules_and_their_unit_tests(tmp_path):
    shipped = _promtool("check", "config", str(OPS / "prometheus.yml"))
    assert shipped.returncode == 0, _output(shipped)
    # with a run linked in, not even the "no file matches" warning remains
    shutil.copy(OPS / "prometheus.yml", tmp_path)
    shutil.copy(OPS / "alerts.yml", tmp_path)
    (tmp_path / "targets").mkdir()
    (tmp_path / "targets" / "run.json").write_text(json.dumps([{"targets": ["127.0.0.1:1"], "labels": {"role": "driver", "id": "0"}}]))
    linked = _promtool("check", "config", str(tmp_path / "prometheus.yml"))
    assert linked.returncode == 0 and "WARNING" not in _output(linked), _output(linked)
    rules = _promtool("check", "rules", str(OPS / "alerts.yml"))
    assert rules.returncode == 0 and "SUCCESS" in _output(rules), _output(rules)
    tested = _promtool("test", "rules", str(OPS / "alerts_test.yml"))
    assert tested.returncode == 0, _output(tested)


@pytest.fixture(scope="module")
def role_stats():
    """stats() of real roles that did some work over the loopback transport, and a driver's stats as its loop builds them."""
    from distpatrol.launch.roles import (
        env_facts,
        make_env_actor,
        make_keys,
        make_learner_actor,
        make_replay_service,
    )
    from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport

    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", ["replay.min_size=16", "learner.batch_size=16"])
    bus, facts = LoopbackBus(), env_facts(cfg)
    service = make_replay_service(cfg, LoopbackTransport(bus), facts=facts)
    learner = make_learner_actor(cfg, LoopbackTransport(bus), prefetch=0, facts=facts)
    actor = make_env_actor(cfg, 0, LoopbackTransport(bus), facts=facts)
    learner.publish_weights()
    actor.start()
    while len(service.buffer) < cfg.replay.min_size:
        actor.step()
    for _ in range(3):
        assert learner.update() is not None
    LoopbackTransport(bus).publisher(make_keys(cfg).transitions(7)).put(b"\x00not a message")  # one rejection
    driver = {"episodes": 4, "policy_lag": 5.0, "worker_restarts": 1, "eval_score": 0.42}
    return {"replay": service.stats(), "learner": learner.stats(), "worker": actor.stats(), "driver": driver}


def _scrape(port: int) -> bytes:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as reply:
        return reply.read()


@needs_promtool
@pytest.mark.slow
@pytest.mark.parametrize("role", ["replay", "learner", "worker", "driver"])
def test_promtool_finds_nothing_to_lint_in_a_roles_scrape(role_stats, role):
    stats = role_stats[role]
    server = MetricsServer(role, "0", lambda: stats)
    try:
        text = _scrape(server.port)
    finally:
        server.close()
    if role == "learner":
        assert b"distpatrol_learner_update_seconds_bucket" in text
    if role == "replay":
        assert b"distpatrol_messages_dropped_total" in text
    linted = _promtool("check", "metrics", stdin=text)
    assert linted.returncode == 0 and not _output(linted).strip(), _output(linted)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LivePrometheus:
    """A Prometheus on 127.0.0.1 running the shipped config and rules, scraping every second."""

    def __init__(self, folder: Path):
        folder.mkdir(parents=True, exist_ok=True)
        config = yaml.safe_load((OPS / "prometheus.yml").read_text())
        config["global"].update(scrape_interval="1s", scrape_timeout="1s", evaluation_interval="1s")
        config["scrape_configs"][0]["file_sd_configs"][0]["refresh_interval"] = "1s"
        (folder / "prometheus.yml").write_text(yaml.safe_dump(config))
        shutil.copy(OPS / "alerts.yml", folder)
        self.targets = folder / "targets"
        self.targets.mkdir()
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(folder / "prometheus.log", "wb")  # noqa: SIM115 (closed in stop)
        self.proc = subprocess.Popen(
            [
                PROMETHEUS, f"--config.file={folder / 'prometheus.yml'}", f"--storage.tsdb.path={folder / 'data'}",
                f"--web.listen-address=127.0.0.1:{self.port}", "--storage.tsdb.retention.time=1h",
            ],
            stdout=self.log, stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 60
        while not self._ready():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"prometheus did not become ready: {(folder / 'prometheus.log').read_text()[-2000:]}")
            time.sleep(0.2)

    def _ready(self) -> bool:
        try:
            with urllib.request.urlopen(self.url + "/-/ready", timeout=2) as reply:
                return reply.status == 200
        except OSError:
            return False

    def get(self, path: str, **params) -> dict:
        url = f"{self.url}{path}?{urllib.parse.urlencode(params)}" if params else self.url + path
        with urllib.request.urlopen(url, timeout=5) as reply:
            body = json.loads(reply.read())
        assert body["status"] == "success", body
        return body["data"]

    def query(self, expr: str) -> list[dict]:
        return self.get("/api/v1/query", query=expr)["result"]

    def value(self, expr: str) -> float | None:
        """The expression's one value now (None while it has none)."""
        result = self.query(expr)
        return float(result[0]["value"][1]) if result else None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.log.close()


@pytest.fixture
def prometheus(tmp_path, non_loopback_listeners):
    exposed = non_loopback_listeners()
    live = LivePrometheus(tmp_path / "prometheus")
    yield live
    live.stop()
    assert live.proc.returncode is not None
    with pytest.raises(ConnectionRefusedError):  # nothing listens on its port any more
        socket.create_connection(("127.0.0.1", live.port), timeout=2)
    assert non_loopback_listeners() <= exposed, "something listens beyond 127.0.0.1"


@needs_prometheus
@pytest.mark.ray
@pytest.mark.zenoh
@pytest.mark.slow
def test_prometheus_scrapes_a_live_ray_run_through_its_targets_file(prometheus, tmp_path):
    pytest.importorskip("ray")
    from distpatrol.launch.distributed import train_distributed
    from distpatrol.metrics.exporter import TARGETS_FILE

    cfg = load_config(
        ExperimentConfig, "configs/smoke.yaml",
        ["backend=ray", "replay.min_size=16", "learner.batch_size=16", "train.workers=1", "train.episodes=100000",
         "train.eval_every=100000", "train.checkpoint_every=100000"],
    )
    run = tmp_path / "run"
    link = prometheus.targets / f"{RUN}.json"
    link.symlink_to(run / TARGETS_FILE)  # linked before the run writes it, as ops/README.md shows
    selector = f'{{run="{RUN}"}}'
    seen: dict[str, list[float]] = {"env_steps": [], "updates_count": [], "p50": []}
    roles: set[str] = set()
    later: dict = {}

    def watch(stats, elapsed):
        for key, expr in (
            ("env_steps", f"sum(distpatrol_env_steps_total{selector})"),
            ("updates_count", f"sum(distpatrol_learner_update_seconds_count{selector})"),
            ("p50", f"histogram_quantile(0.5, sum by (le) (rate(distpatrol_learner_update_seconds_bucket{selector}[5s])))"),
        ):
            value = prometheus.value(expr)
            if value is not None and math.isfinite(value):
                seen[key].append(value)
        roles.update(s["metric"]["role"] for s in prometheus.query(f"up{selector} == 1"))
        # series go stale once the run's ports close: read the labels while it is scraped
        later["info"] = prometheus.query(f"distpatrol_build_info{selector}") or later.get("info", [])
        later["renamed"] = later.get("renamed", []) + prometheus.query('{__name__=~"distpatrol_.+", exported_role!=""}')
        memory = prometheus.value(f'sum(distpatrol_process_resident_memory_bytes{{run="{RUN}", role="learner"}})')
        later["memory"] = memory if memory is not None else later.get("memory")

    train_distributed(cfg, run, on_status=watch, seconds=30.0)
    assert roles == {"driver", "replay", "learner", "worker"}, roles
    for key in ("env_steps", "updates_count"):
        values = seen[key]
        assert len(set(values)) >= 2 and values[-1] > values[0], f"{key} did not grow in Prometheus: {values}"
        assert values == sorted(values), f"{key} went down: {values}"
    assert seen["p50"] and all(0 < v < 10 for v in seen["p50"]), seen["p50"]
    # the shipped config's labels: run from the link, the roles' own role/id, nothing renamed
    assert not later["renamed"]
    assert {s["metric"]["role"] for s in later["info"]} == roles and all(s["metric"]["version"] for s in later["info"])
    assert later["memory"] > 0
    (group,) = prometheus.get("/api/v1/rules")["groups"]
    assert group["name"] == "distpatrol" and len(group["rules"]) >= 9
