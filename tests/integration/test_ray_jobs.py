"""`ray job submit` against a running Ray head: `distpatrol train` joins it with ray.address=auto, token auth on, loopback only.

The module starts a real head with `ray start --head` (dashboard and Jobs API on 127.0.0.1, a
fresh token in RAY_AUTH_TOKEN, HOME and Ray's temp dir in a throwaway folder, so ~/.ray is never
touched), submits jobs with the Ray CLI, and stops the head at the end.

The head is stopped by the ids of its own processes rather than with `ray stop --force`: `ray stop`
kills every Ray process of this user on the machine, including the Ray instances of other test
runs sharing it. `ray start` runs as the leader of a new session here, every process of the head
(and each worker process its raylet forks) inherits that session, so SIGTERM and then SIGKILL to the
members of that session stop exactly this cluster, as `ray stop --force` would on a machine of
its own.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytestmark = [pytest.mark.ray, pytest.mark.zenoh, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent  # the venv's ray and distpatrol scripts
TERMINAL = {"SUCCEEDED", "FAILED", "STOPPED"}


@dataclass
class Head:
    """A running Ray head: its Jobs API address, the environment of its clients, its session id."""

    address: str
    env: dict[str, str]
    token: str
    session: int
    folder: Path

    def ray(self, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
        """Run the Ray CLI with this head's environment (token included)."""
        return subprocess.run(
            [str(BIN / "ray"), *args], env=self.env, capture_output=True, text=True, timeout=timeout, check=False,
        )

    def job_status(self, job_id: str, token: str | None = None) -> str:
        """A job's status from the Jobs REST API (HTTP error code as text when refused)."""
        request = urllib.request.Request(f"{self.address}/api/jobs/{job_id}")
        if token is not None:
            request.add_header("Authorization", f"Bearer {token}")
        try:
            with urllib.request.urlopen(request, timeout=10) as reply:
                return json.loads(reply.read())["status"]
        except urllib.error.HTTPError as error:
            return f"HTTP {error.code}"


def _free_ports(n: int) -> list[int]:
    """`n` distinct TCP ports of 127.0.0.1 that were free a moment ago."""
    sockets = [socket.socket() for _ in range(n)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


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


def _stop_session(session: int, grace_s: float = 5.0) -> None:
    """SIGTERM every process of `session`, then SIGKILL what is left after `grace_s` seconds."""
    for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
        for pid in _session_members(session):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait_s
        while _session_members(session) and time.monotonic() < deadline:
            time.sleep(0.2)
        if not _session_members(session):
            return


@pytest.fixture(scope="module")
def ray_head(ray_processes, non_loopback_listeners):
    before, exposed = ray_processes(), non_loopback_listeners()
    folder = Path(tempfile.mkdtemp(prefix="dpj", dir="/tmp"))  # short: Ray's unix socket paths must stay under 108 bytes
    token = secrets.token_hex(32)
    gcs, dashboard, client, agent = _free_ports(4)
    env = {
        **{k: v for k, v in os.environ.items() if not k.startswith("RAY_")},
        "HOME": str(folder),
        "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",  # the job's entrypoint finds distpatrol there
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": token,
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",  # every Ray socket on 127.0.0.1 (MACHINE_FACTS)
        "RAY_USAGE_STATS_ENABLED": "0",
        "PYTHONUNBUFFERED": "1",
    }
    start = subprocess.Popen(
        [
            str(BIN / "ray"), "start", "--head", "--node-ip-address=127.0.0.1", f"--port={gcs}",
            "--dashboard-host=127.0.0.1", f"--dashboard-port={dashboard}", "--num-cpus=2", "--include-dashboard=true",
            f"--ray-client-server-port={client}", f"--dashboard-agent-listen-port={agent}",
            f"--temp-dir={folder / 'ray'}", "--disable-usage-stats",
        ],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )
    session = start.pid  # the leader of the new session: every process of the head belongs to it
    head = Head(f"http://127.0.0.1:{dashboard}", env, token, session, folder)
    try:
        out, _ = start.communicate(timeout=120)
        assert start.returncode == 0, out[-3000:]
        assert ray_processes() - before, "ray start left no Ray process running"
        assert non_loopback_listeners() <= exposed, "the Ray head listens beyond 127.0.0.1"
        yield head
    finally:
        if start.poll() is None:
            start.kill()
        _stop_session(session)
        shutil.rmtree(folder, ignore_errors=True)
    deadline = time.monotonic() + 15
    while ray_processes() - before and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not ray_processes() - before, "Ray processes outlived the head's stop"
    assert not _session_members(session)
    assert non_loopback_listeners() <= exposed


def _submit(head: Head, working_dir: Path, entrypoint: list[str], non_loopback_listeners, exposed, env_vars=None) -> str:
    """Submit a job, follow it through the REST API until it ends, checking that nothing listens beyond loopback meanwhile."""
    job_id = f"distpatrol-{uuid.uuid4().hex[:8]}"
    options = ["--runtime-env-json", json.dumps({"env_vars": env_vars})] if env_vars else []
    submitted = head.ray(
        "job", "submit", "--address", head.address, "--working-dir", str(working_dir), "--submission-id", job_id,
        "--no-wait", *options, "--", *entrypoint,
    )
    assert submitted.returncode == 0, submitted.stdout[-3000:] + submitted.stderr[-3000:]
    deadline = time.monotonic() + 300
    status = head.job_status(job_id, head.token)
    while status not in TERMINAL and time.monotonic() < deadline:
        assert non_loopback_listeners() <= exposed, "a role of the job listens beyond 127.0.0.1"
        time.sleep(2)
        status = head.job_status(job_id, head.token)
    logs = head.ray("job", "logs", "--address", head.address, job_id).stdout
    assert status == "SUCCEEDED", f"job {job_id}: {status}\n{logs[-4000:]}"
    cli = head.ray("job", "status", "--address", head.address, job_id).stdout
    assert f"Job '{job_id}' succeeded" in cli, cli  # what the CLI says of a SUCCEEDED job
    return logs


def _job_folder(tmp_path: Path, *files: Path) -> Path:
    """A small working dir for the job: only the files it names (the package itself is installed)."""
    folder = tmp_path / "job"
    folder.mkdir()
    for f in files:
        shutil.copy(f, folder / f.name)
    return folder


def _assert_run(run: Path) -> None:
    assert (run / "checkpoints" / "final" / "policy.safetensors").is_file()
    assert (run / "checkpoints" / "final" / "state.json").is_file()
    assert (run / "report.md").is_file() and (run / "report.md").read_text().startswith("# Training report")


SMOKE = ["backend=ray", "ray.address=auto", "train.eval_every=1000"]


def test_the_jobs_api_refuses_requests_without_the_token(ray_head):
    assert ray_head.job_status("none", token=None) == "HTTP 401"
    assert ray_head.job_status("none", token="0" * 64) == "HTTP 403"  # a wrong token: forbidden
    assert ray_head.job_status("none", token=ray_head.token) == "HTTP 404"  # authenticated: no such job
    without = {k: v for k, v in ray_head.env.items() if k != "RAY_AUTH_TOKEN"}
    refused = subprocess.run(
        [str(BIN / "ray"), "job", "list", "--address", ray_head.address], env=without,
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert refused.returncode != 0


def test_distpatrol_train_submitted_as_a_job_joins_the_cluster_and_trains(ray_head, tmp_path, non_loopback_listeners):
    exposed = non_loopback_listeners()
    run = tmp_path / "run"
    working_dir = _job_folder(tmp_path, ROOT / "configs" / "smoke.yaml")
    logs = _submit(
        ray_head, working_dir, ["distpatrol", "train", "--config", "smoke.yaml", *SMOKE, "-o", str(run)],
        non_loopback_listeners, exposed,
    )
    assert "Connecting to existing Ray cluster" in logs
    _assert_run(run)


def test_the_cluster_entrypoint_runs_the_roles_through_its_own_zenoh_router(ray_head, tmp_path, non_loopback_listeners):
    exposed = non_loopback_listeners()
    run = tmp_path / "run"
    working_dir = _job_folder(tmp_path, ROOT / "configs" / "smoke.yaml", ROOT / "deploy" / "ray" / "entrypoint.py")
    (port,) = _free_ports(1)
    logs = _submit(
        ray_head, working_dir, ["python", "entrypoint.py", "--config", "smoke.yaml", "train.eval_every=1000", "-o", str(run)],
        non_loopback_listeners, exposed, env_vars={"DISTPATROL_ROUTER_PORT": str(port)},
    )
    # the entrypoint asked the cluster for this node's address: the head's, 127.0.0.1
    assert f"Zenoh router listening on tcp/127.0.0.1:{port}" in logs
    _assert_run(run)
    roles = json.loads((run / "train_log.json").read_text())["roles"]
    sent = sum(w["messages_sent"] for w in roles["workers"])
    replay = roles["replay"]
    assert sent > 0 and replay["messages"] == sent and replay["dropped"] == {}  # every transition went through the router
    with pytest.raises(ConnectionRefusedError):  # the router closed with the job
        socket.create_connection(("127.0.0.1", port), timeout=2)
