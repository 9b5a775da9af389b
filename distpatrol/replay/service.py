"""ReplayService: the replay role, which ingests workers' StepBatches, serves samples and applies priorities."""

from __future__ import annotations

import threading
import time

from distpatrol.replay.buffer import ReplayBuffer
from distpatrol.transport.codec import Codec, DecodeError, DropCounts
from distpatrol.transport.keys import Keys


class ReplayService:
    """A ReplayBuffer behind the transport: every message is decoded strictly, and a bad one is dropped and counted.

    Wire it with `attach(transport)`: transitions from every worker (pub/sub), sample requests
    (a queryable) and priorities (pub/sub). With the loopback transport every call runs in the
    caller's thread; with Zenoh, callbacks run on Zenoh's threads and one lock guards the buffer.
    When `block_inserts` is set, an ingest waits while the rate limiter refuses it, which
    back-pressures the worker through Zenoh's BLOCK congestion control.
    """

    #: How long an ingest waits on the rate limiter between checks of `stop`.
    WAIT_S = 0.05

    def __init__(self, buffer: ReplayBuffer, codec: Codec, keys: Keys, *, block_inserts: bool = False):
        self.buffer = buffer
        self.codec = codec
        codec.warm_up()  # load the compiled checks before the first message, not during it
        self.keys = keys
        self.block_inserts = block_inserts
        self.lock = threading.Lock()
        self.sampled_cond = threading.Condition(self.lock)
        self.stopping = False
        self.drops = DropCounts()
        """Messages rejected, by reason (the codec's reasons, plus `duplicate` and `worker`: on another worker's key)."""
        self.messages = 0
        """Valid transition messages taken in."""
        self.ingested = 0
        """Agent-transitions inserted."""
        self.samples_served = 0
        self.not_ready = 0
        """Sample requests answered with "not yet" (min_size or the rate limiter)."""
        self.priority_updates = 0
        self.started = time.monotonic()

    def attach(self, transport) -> None:
        """Subscribe to every worker's transitions and the priorities, and serve sample requests."""
        transport.subscribe(self.keys.transitions_all, self.ingest)
        transport.subscribe(self.keys.priorities, self.apply_priorities)
        transport.queryable(self.keys.sample, self.serve_sample)

    def ingest(self, key: str, payload: bytes) -> int:
        """Decode a transitions message and insert it; returns the agent-transitions inserted (0 when dropped)."""
        try:
            batch = self.codec.decode_step_batch(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return 0
        if self.keys.transitions_worker(key) != batch.worker:
            self.drops.add("worker")  # a batch must arrive on its own worker's key
            return 0
        with self.lock:
            if 0 < batch.seq < self.buffer.next_seq.get(batch.worker, 0):  # seq 0 again: a restarted worker
                self.drops.add("duplicate")
                return 0
            while self.block_inserts and not self.stopping and not self.buffer.can_insert(batch.valid.sum()):
                self.sampled_cond.wait(self.WAIT_S)
            inserted = self.buffer.add(batch)
            self.messages += 1
            self.ingested += inserted
        return inserted

    def serve_sample(self, payload: bytes) -> bytes:
        """Answer a sample request with a batch, or with "not yet"; a bad request gets "not yet" too."""
        try:
            request = self.codec.decode_sample_request(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return self.codec.encode_sample(None, 0)
        with self.lock:
            sample = self.buffer.sample(request.batch_size, request.beta)
            if sample is None:
                self.not_ready += 1
            else:
                self.samples_served += 1
                self.sampled_cond.notify_all()
        return self.codec.encode_sample(sample, request.request_id)

    def apply_priorities(self, key: str, payload: bytes) -> int:
        """Write back new priorities of sampled slots still holding the same transitions; returns how many applied."""
        try:
            msg = self.codec.decode_priorities(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return 0
        with self.lock:
            applied = self.buffer.update_priorities(msg.index, msg.generation, msg.priorities)
            self.priority_updates += 1
        return applied

    def stop(self) -> None:
        """Release ingests waiting on the rate limiter."""
        with self.lock:
            self.stopping = True
            self.sampled_cond.notify_all()

    def stats(self) -> dict:
        """Counters for progress lines and metrics: the buffer's, plus messages, drops and ingest rate."""
        with self.lock:
            buffer = self.buffer.stats()
        elapsed = max(time.monotonic() - self.started, 1e-9)
        return {
            **buffer,
            "messages": self.messages,
            "ingested": self.ingested,
            "ingest_per_s": self.ingested / elapsed,
            "samples_served": self.samples_served,
            "not_ready": self.not_ready,
            "priority_updates": self.priority_updates,
            "dropped": dict(self.drops.counts),
        }
