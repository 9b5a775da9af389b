"""Zenoh between processes on 127.0.0.1: ordered delivery, strict rejection by reason, clean exits and freed ports."""

from __future__ import annotations

import multiprocessing
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from distpatrol.transport.codec import Codec, DecodeError, DropCounts, Limits
from distpatrol.transport.endpoints import free_tcp_endpoint
from distpatrol.transport.keys import Keys
from distpatrol.transport.zenoh import ZenohTransport
from distpatrol.types import StepBatch, StepState

pytestmark = pytest.mark.zenoh

LIMITS = Limits(n_agents=3, height=9, width=11, trail_length=4, max_message_bytes=1 << 16)
KEYS = Keys("itest")
BATCHES = 40
BULK = 2000
TIMEOUT_S = 15.0


def make_batch(seq: int) -> StepBatch:
    """Batch `seq` of worker 1, the same in every process."""
    rng = np.random.default_rng(seq)
    lakes, n, h, w, t = 4, LIMITS.n_agents, LIMITS.height, LIMITS.width, LIMITS.trail_length
    return StepBatch(
        worker=1, seq=seq, version=seq // 10, lakes=np.arange(lakes), first=np.full(lakes, seq == 0),
        state=StepState(
            idleness=rng.integers(0, 256, (lakes, h, w), dtype=np.uint8),
            estimate=rng.integers(0, 256, (lakes, h, w), dtype=np.uint8),
            positions=rng.integers(0, h, (lakes, n, 2)).astype(np.int16),
            active=np.ones((lakes, n), dtype=bool),
            trail=np.full((lakes, n, t, 2), -1, dtype=np.int16),
        ),
        actions=rng.integers(0, 8, (lakes, n)).astype(np.int8), rewards=rng.random((lakes, n), dtype=np.float32),
        terminated=np.zeros((lakes, n), dtype=bool), valid=np.ones((lakes, n), dtype=bool),
    )


def payloads(kind: str):
    """What a child publishes, by `kind`.

    "valid": BATCHES valid batches; "mixed": the same with garbage, truncated and oversized payloads
    between them; "bulk": BULK numbered 10 KB payloads (more than the link and Zenoh's queues hold).
    """
    if kind == "bulk":
        yield from (i.to_bytes(4, "little") + bytes(10_000) for i in range(BULK))
        return
    codec = Codec(LIMITS)
    for seq in range(BATCHES):
        payload = codec.encode_step_batch(make_batch(seq))
        bad = (b"\xc1garbage", payload[: len(payload) // 2], bytes(LIMITS.max_message_bytes + 1))
        yield from (*bad[: seq % 4 if kind == "mixed" else 0], payload)


def publish_child(conn, endpoint: str, kind: str, close: bool) -> None:
    """Publish `payloads(kind)` on worker 1's key and send their count as ASCII on `conn`.

    Then waits for the receiver's word (closing earlier would drop what is still in flight) and
    leaves closing to the exit hook unless `close`.
    """
    transport = ZenohTransport(connect=[endpoint])
    publisher = transport.publisher(KEYS.transitions(1))
    if not publisher.wait_matching(TIMEOUT_S):
        raise SystemExit(3)
    sent = 0
    for payload in payloads(kind):
        publisher.put(payload)
        sent += 1
    conn.send_bytes(str(sent).encode())
    conn.poll(TIMEOUT_S)
    if close:
        transport.close()


class Receiver:
    """Decodes every transitions payload; valid batches are kept in arrival order, the rest counted by reason."""

    def __init__(self, endpoint: str, *, inline: bool = False):
        self.codec = Codec(LIMITS)
        self.batches: list[StepBatch] = []
        self.drops = DropCounts()
        self.received = 0
        self.threads: set[str] = set()
        """Names of the threads the callback ran on."""
        self.transport = ZenohTransport(listen=[endpoint])
        self.transport.subscribe(KEYS.transitions_all, self.on_payload, inline=inline)

    def on_payload(self, key: str, payload: bytes) -> None:
        assert KEYS.transitions_worker(key) == 1
        self.threads.add(threading.current_thread().name)
        try:
            self.batches.append(self.codec.decode_step_batch(payload))
        except DecodeError as error:
            self.drops.add(error.reason)
        self.received += 1

    def wait(self, count: int) -> bool:
        deadline = time.monotonic() + TIMEOUT_S
        while self.received < count and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.received == count


@pytest.fixture
def spawn(monkeypatch):
    """Start publish_child in a spawned process (it imports this module, so its folder goes on sys.path)."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2]))
    ctx = multiprocessing.get_context("spawn")
    started = []

    def start(endpoint: str, kind: str = "valid", *, close: bool = True):
        ours, theirs = ctx.Pipe()
        process = ctx.Process(target=publish_child, args=(theirs, endpoint, kind, close), daemon=True)
        process.start()
        started.append(process)
        return process, ours

    yield start
    for process in started:
        if process.is_alive():
            process.kill()
        process.join(5)


def sent_count(conn) -> int:
    assert conn.poll(TIMEOUT_S), "the publisher sent no count"
    return int(conn.recv_bytes())


def finish(process, conn) -> None:
    """Let the publisher go and check it exits cleanly."""
    conn.send_bytes(b"done")
    process.join(TIMEOUT_S)
    assert process.exitcode == 0


@pytest.mark.parametrize("inline", [False, True])
def test_every_batch_arrives_in_order_and_bit_exact(spawn, inline):
    endpoint = free_tcp_endpoint()
    receiver = Receiver(endpoint, inline=inline)
    try:
        process, conn = spawn(endpoint)
        sent = sent_count(conn)
        assert sent == BATCHES and receiver.wait(sent)
        finish(process, conn)
    finally:
        receiver.transport.close()
    assert [b.seq for b in receiver.batches] == list(range(BATCHES)) and receiver.drops.total == 0
    for got in receiver.batches[:: BATCHES // 8]:
        want = make_batch(got.seq)
        assert got.state.idleness.tobytes() == want.state.idleness.tobytes()
        assert got.rewards.tobytes() == want.rewards.tobytes() and got.version == want.version
    # The hand-off goes to one Python thread named after pyo3; inline, the callback runs on Zenoh's network threads
    # (any of them: a link's task may move), foreign to Python
    if inline:
        assert receiver.threads and not any("pyo3" in name for name in receiver.threads)
    else:
        assert len(receiver.threads) == 1 and "pyo3" in receiver.threads.pop()


def test_bad_payloads_are_counted_by_reason_and_valid_ones_still_arrive(spawn):
    endpoint = free_tcp_endpoint()
    receiver = Receiver(endpoint)
    try:
        process, conn = spawn(endpoint, "mixed")
        assert receiver.wait(sent_count(conn))
        finish(process, conn)
    finally:
        receiver.transport.close()
    per_reason = BATCHES // 4  # seq % 4 == 1, 2, 3: garbage; + truncated; + oversized
    assert receiver.drops.counts == {"malformed": 5 * per_reason, "oversized": per_reason}
    assert [b.seq for b in receiver.batches] == list(range(BATCHES))
    assert receiver.transport.handler_errors == 0


def test_processes_exit_cleanly_and_the_port_is_freed(spawn):
    endpoint = free_tcp_endpoint()
    receiver = Receiver(endpoint)
    process, conn = spawn(endpoint, close=False)  # the child relies on the exit hook to close its session
    assert receiver.wait(sent_count(conn))
    finish(process, conn)
    receiver.transport.close()
    receiver.transport.close()
    deadline = time.monotonic() + 5
    while any("pyo3" in t.name for t in threading.enumerate()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [t.name for t in threading.enumerate() if "pyo3" in t.name]
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    with socket.socket() as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, int(port)))
        sock.listen()
    with ZenohTransport(listen=[endpoint]) as again:
        assert again.listen == (endpoint,)


@pytest.mark.parametrize("inline", [False, True])
def test_a_receiver_stalled_longer_than_zenohs_defaults_loses_nothing(spawn, inline):
    """Zenoh closes a link whose blocked put waited 5 s (and drops what it queued); ZenohTransport waits longer."""
    endpoint = free_tcp_endpoint()
    got: list[int] = []

    def slow(key: str, payload: bytes) -> None:
        got.append(int.from_bytes(payload[:4], "little"))
        if len(got) == 10:
            time.sleep(6.0)

    with ZenohTransport(listen=[endpoint]) as transport:
        transport.subscribe(KEYS.transitions_all, slow, inline=inline)
        process, conn = spawn(endpoint, "bulk")
        assert sent_count(conn) == BULK
        deadline = time.monotonic() + TIMEOUT_S
        while len(got) < BULK and time.monotonic() < deadline:
            time.sleep(0.05)
        finish(process, conn)
    assert got == list(range(BULK))
