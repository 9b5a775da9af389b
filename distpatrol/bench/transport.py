"""Transport throughput: StepBatches from another process over Zenoh into the replay service, against raw Zenoh."""

from __future__ import annotations

import dataclasses
import itertools
import multiprocessing
import os
import threading
import time

import numpy as np

from distpatrol.bench.replay import EPISODE_STEPS, POOL, _random_state, _stream
from distpatrol.config.schema import ReplayConfig
from distpatrol.replay.buffer import ReplayBuffer
from distpatrol.replay.service import ReplayService
from distpatrol.transport.codec import Codec, Limits
from distpatrol.transport.endpoints import free_tcp_endpoint
from distpatrol.transport.keys import Keys
from distpatrol.transport.zenoh import ZenohTransport

#: Run names of the two phases' keys: into the replay service, then raw.
RUNS = ("bench-ingest", "bench-raw")
#: Most messages per second a phase may send (its batches are built before its clock starts).
MAX_RATE = 20_000
#: How long to wait for the publisher to connect, and for the last messages of a phase.
WAIT_S = 30.0
#: The worker id of the batches that fill the buffer before the phases (the publisher is worker 0).
FILLER = 1


def bench_transport(
    *, seconds: float = 4.0, rounds: int = 4, lakes: int = 16, n_agents: int = 4, height: int = 57, width: int = 60,
    trail_length: int = 10, shared_memory: bool = False, seed: int = 0,
) -> dict:
    """Measure agent-transitions/s from a publisher process into a ReplayService, and raw Zenoh's rate.

    A spawned child connects to this process's listener on 127.0.0.1 and publishes, for `seconds`
    per phase, synthetic StepBatches of one worker (`lakes` x `n_agents`, episodes restarting every
    EPISODE_STEPS steps). Phase 1 encodes each batch (its seq grows; the batches are built before the
    clock starts, at most MAX_RATE per second) and this process decodes and inserts it with
    `ReplayService.ingest`; phase 2 puts already-encoded bytes of the same stream and the receiver
    only counts them. Both subscribe inline, as the replay service does (on Zenoh's network thread).
    The phases take turns, `rounds` times each for seconds / rounds, so that a drift of the machine's
    speed falls on both alike; each turn starts once the last one's messages have all arrived. The buffer's state ring is filled and wrapped first (untimed, `_fill`), so phase 1 runs at
    steady state. A phase's rate is its messages over its turns' spans (first to last receipt); raw
    transitions/s takes phase 1's transitions per message. Each process's CPU time (user + system, all
    its threads) over a phase, per message, shows where the time goes: `cores_busy` of 2 on a
    2-core machine means the phase was bound by CPU, not by the link.

    Returns:
        Rates, CPU per message of each process in each phase, bytes per message, drops by reason,
        sequence gaps and the set-up.
    """
    if rounds < 1:
        raise ValueError(f"rounds = {rounds}: expected at least 1")
    codec = Codec(Limits(n_agents=n_agents, height=height, width=width, trail_length=trail_length))
    buffer = ReplayBuffer(
        ReplayConfig(capacity=200_000, min_size=64), n_agents=n_agents, height=height, width=width,
        trail_length=trail_length, gamma=0.99,
    )
    service = ReplayService(buffer, codec, Keys(RUNS[0]))
    _fill(buffer, lakes=lakes, n_agents=n_agents, height=height, width=width, trail_length=trail_length)
    ingest, raw = _Meter(), _Meter()
    endpoint = free_tcp_endpoint()
    ctx = multiprocessing.get_context("spawn")
    ours, theirs = ctx.Pipe()
    shape = dict(lakes=lakes, n_agents=n_agents, height=height, width=width, trail_length=trail_length)
    with ZenohTransport(listen=[endpoint], shared_memory=shared_memory) as transport:
        transport.subscribe(Keys(RUNS[0]).transitions(0), lambda key, payload: ingest.add(
            len(payload), service.ingest(key, payload)), inline=True)
        transport.subscribe(Keys(RUNS[1]).transitions(0), lambda key, payload: raw.add(len(payload), 0), inline=True)
        child = ctx.Process(
            target=_publish, args=(theirs, endpoint, seconds, rounds, shared_memory, seed), kwargs=shape, daemon=True
        )
        child.start()
        try:
            for meter in (ingest, raw) * rounds:
                if not ours.poll(WAIT_S + seconds):
                    raise RuntimeError(f"bench transport: the publisher stopped (exit code {child.exitcode})")
                sent, cpu = ours.recv_bytes().split()
                meter.wait(int(sent), float(cpu), WAIT_S)
                ours.send_bytes(b"next")  # every message of the turn is in: the next turn may start
            child.join(WAIT_S)
        finally:
            if child.is_alive():
                child.kill()
    if child.exitcode != 0:
        raise RuntimeError(f"bench transport: the publisher exited with code {child.exitcode}")
    per_message = ingest.transitions / max(ingest.messages, 1)
    return {
        "bench": "transport",
        "transitions_per_s": round(ingest.rate() * per_message, 1),
        "messages_per_s": round(ingest.rate(), 1),
        "bytes_per_message": round(ingest.bytes / max(ingest.messages, 1), 1),
        "raw_transitions_per_s": round(raw.rate() * per_message, 1),
        "raw_messages_per_s": round(raw.rate(), 1),
        "ratio_vs_raw": round(ingest.rate() / raw.rate(), 3) if raw.rate() else None,
        "cpu_us_per_message": {phase: meter.cpu_us() for phase, meter in (("ingest", ingest), ("raw", raw))},
        "cores_busy": {phase: meter.cores_busy() for phase, meter in (("ingest", ingest), ("raw", raw))},
        "messages": ingest.messages,
        "raw_messages": raw.messages,
        "transitions": ingest.transitions,
        "dropped": dict(service.drops.counts),
        "gaps": buffer.gaps,
        "shared_memory": shared_memory,
        "seconds": seconds,
        "rounds": rounds,
        "lakes": lakes,
        "n_agents": n_agents,
        "map_shape": [height, width],
    }


def _fill(buffer: ReplayBuffer, *, lakes: int, n_agents: int, height: int, width: int, trail_length: int) -> None:
    """Fill the buffer's state ring and wrap it with another worker's batches (untimed), so that the phases run at
    steady state: kernels loaded, and no first touch of the ring's pages.

    Loading the kernels took 2.5-3 s while the publisher process was starting (27 ms alone); writing a
    fresh ring cost a page fault per 4 KiB of every state stored.
    """
    rng = np.random.default_rng(1)
    pool = [_random_state(rng, lakes, n_agents, height, width, trail_length) for _ in range(POOL)]
    batches = _stream(pool, rng, n_agents)
    for batch in itertools.islice(batches, -(-buffer.storage.states // lakes) + EPISODE_STEPS):
        buffer.add(dataclasses.replace(batch, worker=FILLER))


class _Meter:
    """Messages, bytes and transitions received in one phase over its turns, with each turn's span (first to last
    receipt) and this process's CPU time over it summed; the publisher's CPU seconds, as it reported them."""

    def __init__(self):
        self.messages = self.bytes = self.transitions = 0
        self.span = self.cpu = self.sender_cpu = 0.0
        self.timed = 0
        """Messages after the first of each turn: those the spans time."""
        self.first = self.last = self.cpu_first = self.cpu_last = 0.0
        self.in_turn = 0
        self.done = threading.Event()
        self.expected: int | None = None

    def add(self, size: int, transitions: int) -> None:
        now = time.perf_counter()
        if not self.in_turn:
            self.first, self.cpu_first = now, _cpu_seconds()
        self.last = now
        self.in_turn += 1
        self.messages += 1
        self.bytes += size
        self.transitions += transitions
        if self.messages == self.expected:
            self._finish()

    def wait(self, expected: int, sender_cpu: float, timeout: float) -> None:
        """Wait until the turn's `expected` messages (counted over every turn so far) have arrived, then close the
        turn; RuntimeError after `timeout` s."""
        self.done.clear()
        self.expected = expected
        self.sender_cpu += sender_cpu
        if self.messages >= expected:
            self._finish()
        if not self.done.wait(timeout):
            raise RuntimeError(f"bench transport: {self.messages} of {expected} messages arrived")
        if self.in_turn:
            self.span += self.last - self.first
            self.cpu += self.cpu_last - self.cpu_first
            self.timed += self.in_turn - 1
        self.in_turn = 0

    def _finish(self) -> None:
        """Take the CPU time at the end of the turn (what the receiver spent idle since its last receipt is small)."""
        self.cpu_last = _cpu_seconds()
        self.done.set()

    def rate(self) -> float:
        """Messages per second over the turns' spans."""
        return self.timed / self.span if self.span > 0 else 0.0

    def cpu_us(self) -> dict:
        """CPU microseconds per message: the receiver's (over the turns' spans) and the publisher's."""
        count = max(self.timed, 1)
        return {
            "receiver": round(self.cpu / count * 1e6, 1),
            "publisher": round(self.sender_cpu / max(self.messages, 1) * 1e6, 1),
            "wall": round(self.span / count * 1e6, 1),
        }

    def cores_busy(self) -> float:
        """Both processes' CPU time over the phase's wall time: cores kept busy."""
        us = self.cpu_us()
        return round((us["receiver"] + us["publisher"]) / us["wall"], 2) if us["wall"] else 0.0


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process, all threads."""
    times = os.times()
    return times.user + times.system


def _publish(
    conn, endpoint: str, seconds: float, rounds: int, shared_memory: bool, seed: int, *, lakes: int, n_agents: int,
    height: int, width: int, trail_length: int,
) -> None:
    """The publisher process: the phases on worker 0's key in turns, each turn followed by the messages sent so far and
    its CPU seconds as ASCII on `conn`, and started only when the receiver says the last one's all arrived.

    Closes its session only when the receiver says so: closing earlier would drop what is in flight.
    """
    codec = Codec(Limits(n_agents=n_agents, height=height, width=width, trail_length=trail_length))
    with ZenohTransport(connect=[endpoint], shared_memory=shared_memory) as transport:
        sources, publishers = [], []
        for run, encoded in zip(RUNS, (False, True)):
            rng = np.random.default_rng(seed)
            pool = [_random_state(rng, lakes, n_agents, height, width, trail_length) for _ in range(POOL)]
            stream = _stream(pool, rng, n_agents)
            if encoded:  # raw: the same bytes, built before the clock starts
                batches = itertools.cycle([codec.encode_step_batch(next(stream)) for _ in range(2 * EPISODE_STEPS)])
            else:  # the worker's batches are built before the clock too: only encoding is timed
                batches = map(codec.encode_step_batch, list(itertools.islice(stream, int(seconds * MAX_RATE))))
            publisher = transport.publisher(Keys(run).transitions(0))
            if not publisher.wait_matching(WAIT_S):
                raise SystemExit(f"no subscriber matched {run}")
            sources.append(batches)
            publishers.append(publisher)
        sent = [0, 0]
        for _ in range(rounds):
            for phase, (batches, publisher) in enumerate(zip(sources, publishers)):
                start, cpu = time.perf_counter(), _cpu_seconds()
                for payload in batches:
                    publisher.put(payload)
                    sent[phase] += 1
                    if time.perf_counter() - start >= seconds / rounds:
                        break
                conn.send_bytes(f"{sent[phase]} {_cpu_seconds() - cpu:.6f}".encode())
                if not conn.poll(WAIT_S):
                    raise SystemExit("the receiver did not take the turn's messages")
                conn.recv_bytes()
