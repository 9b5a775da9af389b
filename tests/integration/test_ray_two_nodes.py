"""Two Ray nodes in two network namespaces: `distpatrol train` submitted as a job trains across them through an mTLS router.

Each namespace stands for a host; a veth pair joins them (10.78.0.1 and 10.78.0.2). The head's
namespace holds the Ray head (GCS, dashboard and Jobs API on 10.78.0.1, token auth on), started
with the custom resource LEARNER_RESOURCE, and a Zenoh router opened with
deploy/zenoh/mtls-acl.json5 (only its endpoint and certificate paths changed: mutual TLS with a
throwaway CA, one certificate per role, and the per-role ACL). The other namespace holds a
second Ray node with WORKER_RESOURCE. The job runs `distpatrol train` with
ray.learner_resource and ray.worker_resource naming those, so the replay service and the learner
run on the head and both env workers on the other node, every role in client mode through the router.

The test reads the roles' counters from their metrics endpoints (metrics.host=auto: on their
nodes' addresses, listed in the run's prometheus_targets.json) through a helper in the head's
namespace: the learner trains, the replay service counts no sequence gap, every worker applied
weights. Then it SIGKILLs every process of the worker node (its session), starts the node
again, and checks that Ray places the workers there again, the driver counts their restarts,
they apply weights again and the learner went on updating throughout. `ray job stop` ends the
run (SIGTERM: the driver stops the workers and writes its final checkpoint and train_log.json).

Every Ray process of a node runs in the session `ray start` led (as in test_ray_jobs.py), so
each node is stopped by its session's ids, never with `ray stop`. Nothing new listens in this
test's own namespace. Inside the two namespaces (lo and the veth only) Ray 2.61 binds its GCS,
raylet, core workers and autoscaler metrics to the wildcard address, as it does for any node
address other than 127.0.0.1; distpatrol's router and metrics endpoints bind the node's address.
About five minutes on two busy cores: most of it Ray and the roles' processes starting.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytestmark = [pytest.mark.ray, pytest.mark.zenoh, pytest.mark.slow, pytest.mark.long]

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent  # the venv's ray and distpatrol scripts
HEAD_IP, WORKER_IP, PREFIX = "10.78.0.1", "10.78.0.2", 24
GCS_PORT, DASHBOARD_PORT, ROUTER_PORT = 6379, 8265, 7447  # free: each namespace is a fresh network stack
#: Every agent port of a node named: with a port left 0 the raylet waits for the agent to write it to a file, and
#: aborts after 15 s, which a dashboard agent importing on two busy cores can miss (Ray 2.61, node_manager.cc).
AGENT_LISTEN_PORT = 52365
AGENT_PORTS = (f"--dashboard-agent-listen-port={AGENT_LISTEN_PORT}", "--dashboard-agent-grpc-port=52366",
               "--metrics-export-port=52367", "--runtime-env-agent-port=52368", "--ray-client-server-port=10001")
NODE_ID = re.compile(r"Setting node ID node_id=([0-9a-f]+)")
LEARNER_RESOURCE, WORKER_RESOURCE = "dp_learner_node", "dp_worker_node"
WORKERS = 2
ROLES = ("replay", "learner", "worker", "driver")

#: Bounds of every wait (seconds); each failure says what it waited for and shows the log tail.
START_S = 150.0  # a Ray node up and registered, the router listening
TRAIN_S = 360.0  # from submission until every role is placed, trains and every worker applied weights
NODE_DEATH_S = 60.0  # the head notices the killed node (health checks every second, see `_head_env`)
BACK_S = 300.0  # the restarted node's workers placed again, started and on new weights
STOP_S = 90.0  # `ray job stop` until the job has ended


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=False)
    if check and done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")
    return done


@pytest.fixture
def netns():
    """{"head": namespace, "worker": namespace}, joined by a veth pair; names unique to this run, deleted after."""
    if shutil.which("ip") is None:
        pytest.skip("iproute2's `ip` is not installed")
    tag = f"{os.getpid() % 100_000:05d}{secrets.token_hex(2)}"
    names = {"head": f"dph{tag}", "worker": f"dpn{tag}"}
    veths = {"head": f"dvh{tag}", "worker": f"dvn{tag}"}  # at most 15 characters, as Linux wants
    addresses = {"head": HEAD_IP, "worker": WORKER_IP}
    try:
        probe = _ip("netns", "add", names["head"], check=False)
        if probe.returncode != 0:
            pytest.skip(f"`ip netns add` is not permitted here: {probe.stderr.strip()}")
        _ip("netns", "add", names["worker"])
        _ip("link", "add", veths["head"], "type", "veth", "peer", "name", veths["worker"])
        for role, ns in names.items():
            _ip("link", "set", veths[role], "netns", ns)
            _ip("-n", ns, "addr", "add", f"{addresses[role]}/{PREFIX}", "dev", veths[role])
            _ip("-n", ns, "link", "set", veths[role], "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield names
    finally:
        for ns in names.values():
            _ip("netns", "del", ns, check=False)
        _ip("link", "del", veths["head"], check=False)  # only there when moving it into a namespace failed
        left = _ip("netns", "list").stdout
        assert not [ns for ns in names.values() if ns in left], f"namespaces left behind: {left}"
        links = _ip("link", "show").stdout
        assert not [v for v in veths.values() if v in links], "a veth outlived its namespace"


# --- processes by session ------------------------------------------------------------------------


def _session_members(session: int) -> list[int]:
    """PIDs of the live processes in session `session` (field 6 of /proc/<pid>/stat)."""
    members = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            stat = (proc / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, pgrp, session, ...
        if int(fields[3]) == session and fields[0] != "Z":
            members.append(int(proc.name))
    return members


def _signal_session(session: int, sig: int, wait_s: float) -> bool:
    """Send `sig` to every process of `session`; whether none is left within `wait_s` seconds."""
    for pid in _session_members(session):
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + wait_s
    while _session_members(session) and time.monotonic() < deadline:
        time.sleep(0.2)
    return not _session_members(session)


def _stop_session(session: int, grace_s: float = 5.0) -> None:
    """SIGTERM every process of `session`, then SIGKILL what is left after `grace_s` seconds."""
    if not _signal_session(session, signal.SIGTERM, grace_s):
        _signal_session(session, signal.SIGKILL, 5.0)


def _tail(path: Path, n: int = 4000) -> str:
    try:
        return path.read_text(errors="replace")[-n:]
    except OSError as error:
        return f"({path}: {error})"


def _until(what: str, ready, timeout: float, log, every_s: float = 2.0):
    """Poll `ready()` until it returns something truthy; fail after `timeout` s naming `what`, with `log()` (a log tail)."""
    deadline = time.monotonic() + timeout
    while True:
        value = ready()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout:.0f} s\n{log()}")
        time.sleep(every_s)


# --- the cluster ---------------------------------------------------------------------------------


@dataclass
class Cluster:
    """Two Ray nodes and a Zenoh router in two namespaces, and the environment their Ray clients need."""

    ns: dict[str, str]
    folder: Path
    env: dict[str, str]
    pki: dict[str, tuple[Path, Path]]
    sessions: dict[str, int] = field(default_factory=dict)
    """The session id of each node's `ray start` ("head", "worker")."""
    router: subprocess.Popen | None = None

    @property
    def jobs_api(self) -> str:
        return f"http://{HEAD_IP}:{DASHBOARD_PORT}"

    def log(self, name: str) -> Path:
        return self.folder / f"{name}.log"

    def start_node(self, name: str, *args: str) -> None:
        """`ray start` in namespace `name` as the leader of a new session (every process of the node joins it)."""
        log = self.log(f"ray-{name}")
        with log.open("a") as out:
            start = subprocess.Popen(
                ["ip", "netns", "exec", self.ns[name], str(BIN / "ray"), "start", *args, *AGENT_PORTS,
                 "--disable-usage-stats", "--object-store-memory=100000000"],
                env=self.env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
            )
        self.sessions[name] = start.pid
        temp = self.folder / ("ray" if name == "head" else "rayw")
        try:
            deadline = time.monotonic() + START_S
            while start.poll() is None and time.monotonic() < deadline:
                _write_agent_port_files(temp)
                time.sleep(0.25)
            code = start.wait(0.1)
        except subprocess.TimeoutExpired:
            start.kill()
            raise AssertionError(f"ray start on the {name} node did not return within {START_S} s\n{_tail(log)}") from None
        assert code == 0, f"ray start on the {name} node: exit {code}\n{_tail(log)}"

    def ray(self, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
        """The Ray CLI in the head's namespace, with the cluster's token in its environment."""
        return subprocess.run(
            ["ip", "netns", "exec", self.ns["head"], str(BIN / "ray"), *args],
            env=self.env, capture_output=True, text=True, timeout=timeout, check=False,
        )

    def fetch(self, urls: list[str], *, token: bool = False) -> list[tuple[int, str]]:
        """(HTTP status, body) of each URL, fetched from the head's namespace (this file's `http` helper, no Ray import)."""
        done = subprocess.run(
            ["ip", "netns", "exec", self.ns["head"], sys.executable, str(Path(__file__).resolve()), "http",
             json.dumps({"urls": urls, "token": token})],
            env=self.env, capture_output=True, text=True, timeout=60, check=False,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        return [tuple(pair) for pair in json.loads(done.stdout)]

    def job_status(self, job_id: str) -> str:
        (code, body), = self.fetch([f"{self.jobs_api}/api/jobs/{job_id}"], token=True)
        return json.loads(body)["status"] if code == 200 else f"HTTP {code}"

    def job_logs(self, job_id: str) -> str:
        (code, body), = self.fetch([f"{self.jobs_api}/api/jobs/{job_id}/logs"], token=True)
        return json.loads(body)["logs"][-6000:] if code == 200 else f"(job logs: HTTP {code})"

    def nodes(self) -> list[dict]:
        """The cluster's live nodes as the dashboard lists them."""
        (code, body), = self.fetch([f"{self.jobs_api}/api/v0/nodes?detail=true&limit=100"], token=True)
        if code != 200:
            return []
        return [n for n in json.loads(body)["data"]["result"]["result"] if n["state"] == "ALIVE"]


def _write_agent_port_files(temp: Path) -> None:
    """Write the dashboard agent's listen-port file for every raylet of `temp` that waits for it.

    Ray 2.61 passes that port (AGENT_LISTEN_PORT, fixed by AGENT_PORTS) to the agent but not to the
    raylet, which reads it from <session>/dashboard_agent_listen_port_<node id> once the agent has
    written it, and aborts the node after 15 s without it: an agent importing its modules on two busy
    cores took 25 s here. The file holds the port the agent binds anyway (it rewrites the same number).
    """
    for session in temp.glob("session_2*"):
        for out in session.glob("logs/raylet*.out"):
            try:
                ids = NODE_ID.findall(out.read_text(errors="replace"))
            except OSError:
                continue
            for node_id in ids:
                port_file = session / f"dashboard_agent_listen_port_{node_id}"
                if not port_file.exists():
                    partial = port_file.with_name(port_file.name + ".partial")
                    partial.write_text(str(AGENT_LISTEN_PORT))
                    partial.replace(port_file)


def _head_env(folder: Path, token: str) -> dict[str, str]:
    return {
        **{k: v for k, v in os.environ.items() if not k.startswith("RAY_")},
        "HOME": str(folder),
        "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",  # the job's entrypoint finds distpatrol there
        "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]),  # this checkout
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": token,
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "1",  # several nodes: each on its namespace's address
        "RAY_USAGE_STATS_ENABLED": "0",
        "RAY_health_check_initial_delay_ms": "1000",  # the GCS notices a dead node within seconds...
        "RAY_health_check_period_ms": "1000",
        "RAY_health_check_timeout_ms": "3000",
        "RAY_health_check_failure_threshold": "5",  # ...but not a node slowed by two busy cores
        "RAY_raylet_start_wait_time_s": "120",  # `ray start` waits this long for its raylet to register
        "RAY_agent_register_timeout_ms": "120000",
        "RAY_JOB_STOP_WAIT_TIME_S": "60",  # `ray job stop`: SIGTERM, and time for the final checkpoint before SIGKILL
        "PYTHONUNBUFFERED": "1",
    }


def _start_head(cluster: Cluster) -> None:
    cluster.start_node(
        "head", "--head", f"--node-ip-address={HEAD_IP}", f"--port={GCS_PORT}", f"--dashboard-host={HEAD_IP}",
        f"--dashboard-port={DASHBOARD_PORT}", "--include-dashboard=true", "--num-cpus=2",
        f"--resources={json.dumps({LEARNER_RESOURCE: 1})}", f"--temp-dir={cluster.folder / 'ray'}",
    )


def _start_worker_node(cluster: Cluster) -> None:
    cluster.start_node(
        "worker", f"--address={HEAD_IP}:{GCS_PORT}", f"--node-ip-address={WORKER_IP}", "--num-cpus=1",
        f"--resources={json.dumps({WORKER_RESOURCE: 1})}", f"--temp-dir={cluster.folder / 'rayw'}",
    )
    _until(
        "the worker node registered with the head",
        lambda: any(n["node_ip"] == WORKER_IP for n in cluster.nodes()), START_S,
        lambda: _tail(cluster.log("ray-worker")), every_s=1.0,
    )


def _start_router(cluster: Cluster) -> None:
    """The mTLS + ACL router, a Python Zenoh session in router mode in the head's namespace (this file's `router` helper)."""
    args = {"endpoint": f"tls/{HEAD_IP}:{ROUTER_PORT}", "ca": str(cluster.pki["ca"][0]),
            "certificate": str(cluster.pki["router"][0]), "key": str(cluster.pki["router"][1])}
    log = cluster.log("router")
    with log.open("w") as err:
        cluster.router = subprocess.Popen(
            ["ip", "netns", "exec", cluster.ns["head"], sys.executable, str(Path(__file__).resolve()), "router",
             json.dumps(args)],
            env=cluster.env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, text=True,
        )
    selector = selectors.DefaultSelector()
    selector.register(cluster.router.stdout, selectors.EVENT_READ)
    ready = selector.select(START_S) and cluster.router.stdout.readline().strip()
    assert ready == "listening", f"the router did not open ({cluster.router.poll()}): {_tail(log)}"


def _in_namespace(ns: str) -> list[int]:
    """PIDs of the processes in network namespace `ns`."""
    return [int(pid) for pid in _ip("netns", "pids", ns).stdout.split()]


def _keep_logs(folder: Path, to: Path) -> None:
    """Copy the cluster's logs out of its throwaway folder (which must stay short, for Ray's socket paths)."""
    to.mkdir(parents=True, exist_ok=True)
    for log in folder.glob("*.log"):
        shutil.copy(log, to)
    for node, temp in (("head", "ray"), ("worker", "rayw")):
        for session in sorted((folder / temp).glob("session_2*")):
            shutil.copytree(session / "logs", to / f"{node}-{session.name}", ignore_dangling_symlinks=True,
                            dirs_exist_ok=True)


@pytest.fixture
def cluster(netns, non_loopback_listeners, tmp_path):
    """The head and the worker node up (the router too); everything stopped, and checked gone, afterwards.

    The logs (the nodes' `ray start`, the router's, every Ray process's) are kept under tmp_path/logs.

    What is left is judged by namespace and session, not by a machine-wide list of Ray processes:
    other Ray instances may run beside this test.
    """
    from distpatrol.testing.tls import make_pki

    pytest.importorskip("cryptography")
    exposed = non_loopback_listeners()
    folder = Path(tempfile.mkdtemp(prefix="dp2n", dir="/tmp"))  # short: Ray's unix socket paths stay under 108 bytes
    leaves = {"router": ("router.distpatrol", [HEAD_IP]), **{r: (f"{r}.distpatrol", []) for r in ROLES}}
    pki = make_pki(folder / "pki", leaves)
    for path in (folder, folder / "pki"):
        path.chmod(0o755)  # the roles' processes read their certificates as this user; the keys stay 0600
    cluster = Cluster(netns, folder, _head_env(folder, secrets.token_hex(32)), pki)
    try:
        _start_router(cluster)
        _start_head(cluster)
        _start_worker_node(cluster)
        assert non_loopback_listeners() <= exposed, "something listens beyond loopback in this test's own namespace"
        yield cluster
    finally:
        for session in cluster.sessions.values():
            _stop_session(session)
        if cluster.router is not None and cluster.router.poll() is None:
            cluster.router.stdin.close()  # the helper closes its session at end of input
            try:
                cluster.router.wait(10)
            except subprocess.TimeoutExpired:
                cluster.router.kill()
                cluster.router.wait(10)
        _keep_logs(folder, tmp_path / "logs")
        shutil.rmtree(folder, ignore_errors=True)
    left = {ns: _in_namespace(ns) for ns in netns.values()}
    assert not any(left.values()), f"processes outlived the nodes' stop: {left}"
    assert not [s for s in cluster.sessions.values() if _session_members(s)], "a node's session has live processes"
    assert non_loopback_listeners() <= exposed


# --- the run -------------------------------------------------------------------------------------


#: A series of one role (labels id and role only: not the per-reason drop counters) and its value.
METRIC = re.compile(r'^(distpatrol_\w+)\{id="\d+",role="\w+"\} (\S+)$', re.MULTILINE)


def _counters(cluster: Cluster, run: Path, roles: tuple[str, ...] | None = None) -> dict[str, dict] | None:
    """{"driver": {...}, "learner": {...}, "replay": {...}, "worker0": {...}, ...}: each role's distpatrol_* series
    from its metrics endpoint (None until the targets file lists every role of `roles`, default all, and each answers)."""
    try:
        groups = json.loads((run / "prometheus_targets.json").read_text())
    except (OSError, ValueError):
        return None
    targets = {f"{g['labels']['role']}{g['labels']['id'] if g['labels']['role'] == 'worker' else ''}": g["targets"][0]
               for g in groups}
    wanted = set(roles or ("driver", "replay", "learner", *(f"worker{w}" for w in range(WORKERS))))
    if not wanted <= set(targets):
        return None
    names = sorted(wanted)
    pages = cluster.fetch([f"http://{targets[n]}/metrics" for n in names])
    if any(code != 200 for code, _ in pages):
        return None
    out = {}
    for name, (_, text) in zip(names, pages, strict=True):
        out[name] = {series: float(value) for series, value in METRIC.findall(text)}
        out[name]["address"] = targets[name]
    return out


def _overrides(cluster: Cluster, run: Path) -> list[str]:
    pki = cluster.folder / "pki"
    return [
        "backend=ray", "ray.address=auto", f"train.workers={WORKERS}", "train.episodes=100000", "train.eval_every=100000",
        "train.checkpoint_every=100000", "run.name=cluster",  # mtls-acl.json5 grants on distpatrol/cluster/
        f"ray.learner_resource={LEARNER_RESOURCE}", f"ray.worker_resource={WORKER_RESOURCE}",
        "transport.mode=client", "transport.protocol=tls", f"transport.router=tls/{HEAD_IP}:{ROUTER_PORT}",
        f"transport.tls_root_ca={cluster.pki['ca'][0]}", "transport.mtls=true",
        f"transport.tls_certificate={pki}/{{role}}.pem", f"transport.tls_private_key={pki}/{{role}}-key.pem",
        "metrics.host=auto", "-o", str(run),
    ]


def test_distpatrol_train_runs_across_two_ray_nodes_and_the_worker_node_comes_back_after_a_kill(cluster, tmp_path):
    run = cluster.folder / "run"  # one machine: both nodes see the folder at this path, as shared storage would be
    job_dir = tmp_path / "job"
    job_dir.mkdir()
    shutil.copy(ROOT / "configs" / "smoke.yaml", job_dir)
    job_id = f"distpatrol-{uuid.uuid4().hex[:8]}"
    submitted = cluster.ray(
        "job", "submit", "--address", cluster.jobs_api, "--working-dir", str(job_dir), "--submission-id", job_id,
        "--no-wait", "--", "distpatrol", "train", "--config", "smoke.yaml", *_overrides(cluster, run),
    )
    assert submitted.returncode == 0, submitted.stdout[-3000:] + submitted.stderr[-3000:]

    def logs() -> str:
        return (f"job {job_id} ({cluster.job_status(job_id)}):\n{cluster.job_logs(job_id)}\n"
                f"router:\n{_tail(cluster.log('router'), 1500)}")

    def alive() -> None:
        status = cluster.job_status(job_id)
        assert status in ("PENDING", "RUNNING"), f"the job ended early: {status}\n{logs()}"

    # 1. the replay service and the learner on the head, both workers on the other node; it trains over the router
    def trained() -> dict | None:
        alive()
        counters = _counters(cluster, run)
        if counters is None or counters["learner"].get("distpatrol_learner_updates_total", 0) <= 0:
            return None
        workers = [counters[f"worker{w}"] for w in range(WORKERS)]
        return counters if all(w.get("distpatrol_weights_applied_total", 0) > 0 for w in workers) else None

    first = _until("the learner updating and every worker on its weights", trained, TRAIN_S, logs)
    assert first["replay"]["address"].startswith(f"{HEAD_IP}:") and first["learner"]["address"].startswith(f"{HEAD_IP}:")
    assert all(first[f"worker{w}"]["address"].startswith(f"{WORKER_IP}:") for w in range(WORKERS)), first
    assert first["replay"]["distpatrol_transition_gaps_total"] == 0, first["replay"]
    assert first["replay"]["distpatrol_replay_inserted_total"] > 0, first["replay"]

    # 2. the worker node killed (SIGKILL to every process of its session) and started again
    killed = cluster.sessions["worker"]
    assert _signal_session(killed, signal.SIGKILL, 10.0), f"the worker node's processes outlived SIGKILL: {_session_members(killed)}"
    _until("the head sees the worker node dead",
           lambda: not any(n["node_ip"] == WORKER_IP for n in cluster.nodes()), NODE_DEATH_S, logs, every_s=1.0)
    alive()

    def learner_on(than: float):
        counters = _counters(cluster, run, ("learner",))
        return counters is not None and counters["learner"]["distpatrol_learner_updates_total"] > than

    updates_at_kill = first["learner"]["distpatrol_learner_updates_total"]
    _until("the learner updating with every worker down", lambda: learner_on(updates_at_kill), NODE_DEATH_S, logs)
    _start_worker_node(cluster)

    def back() -> dict | None:
        alive()
        counters = _counters(cluster, run)
        if counters is None:
            return None
        workers = [counters[f"worker{w}"] for w in range(WORKERS)]
        moved = all(w["address"] != first[f"worker{i}"]["address"] for i, w in enumerate(workers))  # new processes
        applied = all(w.get("distpatrol_weights_applied_total", 0) > 0 for w in workers)
        restarted = counters["driver"].get("distpatrol_worker_restarts_total") == WORKERS
        return counters if moved and applied and restarted else None

    again = _until("both workers placed again on the new worker node and on the learner's weights", back, BACK_S, logs)
    assert all(again[f"worker{w}"]["address"].startswith(f"{WORKER_IP}:") for w in range(WORKERS)), again
    assert again["learner"]["distpatrol_learner_updates_total"] > first["learner"]["distpatrol_learner_updates_total"]

    # 3. the run stopped with SIGTERM: the driver checkpoints and writes what every role counted
    stopped = cluster.ray("job", "stop", "--address", cluster.jobs_api, "--no-wait", job_id)
    assert stopped.returncode == 0, stopped.stdout[-2000:] + stopped.stderr[-2000:]
    _until("the job ended after `ray job stop`",
           lambda: cluster.job_status(job_id) in ("STOPPED", "SUCCEEDED", "FAILED"), STOP_S, logs)
    assert (run / "train_log.json").is_file(), f"no train_log.json\n{logs()}"
    log = json.loads((run / "train_log.json").read_text())
    roles = log["roles"]
    assert again["driver"]["distpatrol_role_restarts_total"] == 0, again["driver"]  # replay and learner never crashed
    assert "[train] stopped by SIGTERM" in cluster.job_logs(job_id), logs()  # it checkpointed, and skipped the evaluation
    assert roles["learner"]["updates"] > again["learner"]["distpatrol_learner_updates_total"], roles["learner"]
    replay = roles["replay"]
    # a restarted worker numbers its messages from 0 again: what its killed process had in flight is lost
    # uncounted, everything else arrived (no gap, no duplicate, nothing dropped)
    assert replay["gaps"] == 0 and replay["dropped"] == {}, replay
    sent_after = sum(w["messages_sent"] for w in roles["workers"])
    before_kill = sum(first[f"worker{w}"]["distpatrol_transition_messages_sent_total"] for w in range(WORKERS))
    assert replay["messages"] >= sent_after + before_kill, (replay, sent_after, before_kill)
    assert all(w["weights_applied"] > 0 for w in roles["workers"]), roles["workers"]
    assert (run / "checkpoints" / "final" / "state.json").is_file(), logs()


# --- the helpers, run as this file under `ip netns exec` -------------------------------------------


def _router(args: dict) -> None:
    """Open deploy/zenoh/mtls-acl.json5 as a router on args["endpoint"], print "listening", close at end of input."""
    import zenoh

    config = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh" / "mtls-acl.json5"))
    config.insert_json5("listen/endpoints", json.dumps([args["endpoint"]]))
    for key, value in (("root_ca_certificate", args["ca"]), ("listen_certificate", args["certificate"]),
                       ("listen_private_key", args["key"])):
        config.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    session = zenoh.open(config)
    try:
        print("listening", flush=True)
        sys.stdin.read()
    finally:
        session.close()


def _http(args: dict) -> None:
    """Print [status, body] for each URL (the cluster's token as a bearer token when asked), as one JSON list."""
    direct = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # no proxy from the environment
    out = []
    for url in args["urls"]:
        request = urllib.request.Request(url)
        if args["token"]:
            request.add_header("Authorization", f"Bearer {os.environ['RAY_AUTH_TOKEN']}")
        try:
            with direct.open(request, timeout=20) as reply:
                out.append([reply.status, reply.read().decode()])
        except urllib.error.HTTPError as error:
            out.append([error.code, ""])
        except OSError as error:
            out.append([0, str(error)])
    print(json.dumps(out))


if __name__ == "__main__":
    {"router": _router, "http": _http}[sys.argv[1]](json.loads(sys.argv[2]))
