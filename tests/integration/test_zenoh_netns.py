"""Zenoh between two network namespaces joined by a veth pair: an env worker's transitions reach a replay service, none lost."""

from __future__ import annotations

import json
import os
import secrets
import selectors
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

pytestmark = [pytest.mark.zenoh, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
REPLAY_IP, WORKER_IP, PREFIX = "10.77.0.1", "10.77.0.2", 24
STEPS = 12
TIMEOUT_S = 60.0


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")
    return done


@pytest.fixture
def netns():
    """{"replay": namespace, "worker": namespace}, joined by a veth pair; names unique to this run, deleted after."""
    if shutil.which("ip") is None:
        pytest.skip("iproute2's `ip` is not installed")
    tag = f"{os.getpid() % 100_000:05d}{secrets.token_hex(2)}"
    names = {"replay": f"dpr{tag}", "worker": f"dpw{tag}"}
    veths = {"replay": f"dvr{tag}", "worker": f"dvw{tag}"}  # at most 15 characters, as Linux wants
    addresses = {"replay": REPLAY_IP, "worker": WORKER_IP}
    try:
        probe = _ip("netns", "add", names["replay"], check=False)
        if probe.returncode != 0:
            pytest.skip(f"`ip netns add` is not permitted here: {probe.stderr.strip()}")
        _ip("netns", "add", names["worker"])
        _ip("link", "add", veths["replay"], "type", "veth", "peer", "name", veths["worker"])
        for role, ns in names.items():
            _ip("link", "set", veths[role], "netns", ns)
            _ip("-n", ns, "addr", "add", f"{addresses[role]}/{PREFIX}", "dev", veths[role])
            _ip("-n", ns, "link", "set", veths[role], "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield names
    finally:
        for ns in names.values():
            _ip("netns", "del", ns, check=False)
        _ip("link", "del", veths["replay"], check=False)  # only there when moving it into a namespace failed
        left = _ip("netns", "list").stdout
        assert not [ns for ns in names.values() if ns in left], f"namespaces left behind: {left}"
        links = _ip("link", "show").stdout
        assert not [v for v in veths.values() if v in links], "a veth outlived its namespace"


class Child:
    """A role in a namespace: this file run as a script under `ip netns exec`, talking JSON lines on stdin/stdout."""

    def __init__(self, ns: str, role: str, args: dict, log: Path):
        self.log = log
        command = ["ip", "netns", "exec", ns, sys.executable, str(Path(__file__).resolve()), role, json.dumps(args)]
        with log.open("w") as err:
            self.process = subprocess.Popen(
                command, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, text=True, bufsize=1
            )
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.process.stdout, selectors.EVENT_READ)

    def read(self, timeout: float = TIMEOUT_S) -> dict:
        """The child's next JSON line."""
        if not self.selector.select(timeout):
            raise AssertionError(f"no answer in {timeout} s; its stderr:\n{self.log.read_text()}")
        line = self.process.stdout.readline()
        assert line, f"the child exited ({self.process.poll()}); its stderr:\n{self.log.read_text()}"
        return json.loads(line)

    def ask(self, command: str) -> dict:
        self.process.stdin.write(command + "\n")
        return self.read()

    def finish(self) -> int:
        """Tell the child to close its session and exit; its exit code."""
        self.process.stdin.write("quit\n")
        self.process.stdin.close()
        return self.process.wait(TIMEOUT_S)

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)


def _tls_overrides(folder: Path) -> list[str]:
    """Mutual TLS with a throwaway CA: the replay service's certificate names 10.77.0.1."""
    pytest.importorskip("cryptography")
    from distpatrol.testing.tls import make_pki

    files = make_pki(folder, {"replay": ("replay.distpatrol", [REPLAY_IP]), "worker": ("worker.distpatrol", [])})
    return [
        "transport.protocol=tls", f"transport.tls_root_ca={files['ca'][0]}", "transport.mtls=true",
        f"transport.tls_certificate={folder}/{{role}}.pem", f"transport.tls_private_key={folder}/{{role}}-key.pem",
    ]


@pytest.mark.parametrize("protocol", ["tcp", "tls"])
def test_transitions_cross_the_veth_and_none_is_lost(netns, tmp_path, protocol):
    """Each namespace stands for a host, each role a subprocess under `ip netns exec` (this file run as a script).

    The replay service (a HostedRole, transport.host and metrics.host auto) listens on 10.77.0.1;
    an EnvActor on 10.77.0.2 scrapes its metrics, then publishes to it.
    """
    overrides = ["backend=ray", "transport.host=auto", "metrics.host=auto"]
    if protocol == "tls":
        overrides += _tls_overrides(tmp_path / "pki")
    children = []
    try:
        replay = Child(netns["replay"], "replay", {"overrides": overrides, "node": REPLAY_IP}, tmp_path / "replay.log")
        children.append(replay)
        facts = replay.read()
        (endpoint,) = facts["endpoints"]
        assert endpoint.startswith(f"{protocol}/{REPLAY_IP}:")  # auto: the namespace's own address
        (target,) = facts["metrics"]["targets"]
        assert target.startswith(f"{REPLAY_IP}:")
        worker = Child(
            netns["worker"], "worker", {"overrides": overrides, "node": WORKER_IP, "connect": [endpoint], "scrape": target},
            tmp_path / "worker.log",
        )
        children.append(worker)
        sent = worker.read()
        assert sent["connected"] and sent["scraped"], sent
        assert sent["stats"]["messages_sent"] > STEPS
        deadline = time.monotonic() + TIMEOUT_S
        stats = replay.ask("stats")
        while stats["messages"] < sent["stats"]["messages_sent"] and time.monotonic() < deadline:
            time.sleep(0.1)
            stats = replay.ask("stats")
        assert stats["messages"] == sent["stats"]["messages_sent"]
        assert stats["gaps"] == 0 and stats["dropped"] == {} and stats["ingested"] > 0
        assert worker.finish() == 0 and replay.finish() == 0
    finally:
        for child in children:
            child.kill()


# --- the children -------------------------------------------------------------------------------


def _replay(args: dict) -> None:
    from distpatrol.config.load import load_config
    from distpatrol.config.schema import ExperimentConfig
    from distpatrol.launch.hosted import HostedReplay

    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", args["overrides"])
    role = HostedReplay(cfg, 0, connect=[], node_ip=args["node"])
    try:
        print(json.dumps(role.describe()), flush=True)
        for line in sys.stdin:
            if line.strip() != "stats":
                break
            print(json.dumps(role.stats(), default=float), flush=True)
    finally:
        role.close()


def _worker(args: dict) -> None:
    from distpatrol.config.load import load_config
    from distpatrol.config.schema import ExperimentConfig
    from distpatrol.launch.roles import make_env_actor, open_transport

    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", args["overrides"])
    direct = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # no proxy from the environment
    with direct.open(f"http://{args['scrape']}/metrics", timeout=TIMEOUT_S) as page:  # from the other "host"
        scraped = b"distpatrol_" in page.read()
    transport = open_transport(cfg, connect=args["connect"], role="worker")
    try:
        actor = make_env_actor(cfg, 0, transport)
        connected = transport.wait_for_peers(1, TIMEOUT_S) and actor.publisher.wait_matching(TIMEOUT_S)
        actor.start()
        for _ in range(STEPS):
            actor.step()
        print(json.dumps({"connected": connected, "scraped": scraped, "stats": actor.stats()}), flush=True)
        sys.stdin.readline()  # stay connected until the replay service has counted everything
    finally:
        transport.close()


if __name__ == "__main__":
    {"replay": _replay, "worker": _worker}[sys.argv[1]](json.loads(sys.argv[2]))
