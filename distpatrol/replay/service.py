"""ReplayService: the replay role, which ingests workers' StepBatches, serves samples and applies priorities."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np

from distpatrol.replay.buffer import ReplayBuffer
from distpatrol.replay.shards import shard_of
from distpatrol.replay.snapshot import capture, read_snapshot, release_freed_memory, restore, write_snapshot
from distpatrol.sealed import remove_sealed
from distpatrol.transport.codec import Codec, DecodeError, DropCounts
from distpatrol.transport.keys import Keys
from distpatrol.types import ReplayStatus


#: The credits share while inserts are excused (no limit; a msgpack int).
_UNLIMITED_SHARE = 2**62
#: Transitions keys whose worker id a service keeps parsed (a flood of other keys is parsed each time).
_KNOWN_KEYS = 1024


class ReplayService:
    """A ReplayBuffer behind the transport: every message is decoded strictly, and a bad one is dropped and counted.

    Wire it with `attach(transport)`: transitions from every worker (pub/sub), sample requests
    (a queryable) and priorities (pub/sub). With the loopback transport every call runs in the
    caller's thread; with Zenoh, callbacks run on Zenoh's threads and one lock guards the buffer.
    A callback never waits: with a samples-per-insert ratio, `run` publishes insert credits
    (each of `n_workers` gets an equal share of the rate limiter's headroom) and the workers hold
    their steps (actors.credit_gate), so sample queries always get through. When the learner, once it
    has sampled, asks for nothing for `replay.learner_timeout_s`, the limiter excuses inserts until
    it asks again (the workers keep acting on their last weights while it restarts).

    As shard `shard` of `shards` (replay.shards >= 2, with its shard's `keys`), it takes in only
    the transitions of its workers (`shards.shard_of`), shares its credits among them, and answers
    status queries (`ReplayStatus`), by which the learner splits each batch across the shards.
    """

    #: Seconds between two credit messages when nothing changed (how soon a new worker hears).
    CREDIT_HEARTBEAT_S = 0.5
    #: Shortest time between two credit messages (at most this many seconds late after a change).
    CREDIT_EVERY_S = 0.005

    def __init__(self, buffer: ReplayBuffer, codec: Codec, keys: Keys, *, n_workers: int = 1, shard: int = 0, shards: int = 1):
        self.buffer = buffer
        self.codec = codec
        self.keys = keys
        self.n_workers = n_workers
        self.shards = shards
        self.workers = [w for w in range(n_workers) if shard_of(w, shards) == shard]
        """The workers that write to this shard (all of them with one shard)."""
        if not self.workers:
            raise ValueError(f"replay shard {shard} of {shards} has none of the {n_workers} workers")
        self.gated = buffer.limiter.samples_per_insert is not None
        self.learner_timeout_s = buffer.config.learner_timeout_s if self.gated else None
        self._last_request: float | None = None
        """When the learner last asked for a sample (None: never yet)."""
        self.learner_absences = 0
        """Times the learner went quiet past learner_timeout_s."""
        self.lock = threading.Lock()
        self.changed = threading.Event()
        """Set when a sample or an ingest may have changed the credits."""
        self._stop = threading.Event()
        self._credits = None
        self.credits_published = 0
        self.drops = DropCounts()
        """Messages rejected, by reason: the codec's, plus `worker` and `duplicate` (`_refused`)."""
        self.messages = 0
        """Valid transition messages taken in."""
        self.ingested = 0
        """Agent-transitions inserted."""
        self.samples_served = 0
        self.not_ready = 0
        """Sample requests answered with "not yet" (min_size or the rate limiter)."""
        self.priority_updates = 0
        self.restored_messages = 0
        """Messages the restored snapshot had taken in (sequence numbers per worker, summed); 0 without one."""
        self.restored_gaps = 0
        self.ingest_delay_s = 0.0
        """Seconds each ingest sleeps first: a slow consumer, for chaos scenarios (0: none)."""
        self.started = time.monotonic()
        self._key_workers: dict[str, int] = {}
        """The worker id of each transitions key seen (up to _KNOWN_KEYS of them)."""

    def attach(self, transport) -> None:
        """Subscribe to the transitions (inline: ingest is quick and thread-safe) of every worker (a shard: of its
        workers) and to the priorities, and serve sample and status requests."""
        one = self.shards == 1
        for expression in [self.keys.transitions_all] if one else [self.keys.transitions(w) for w in self.workers]:
            transport.subscribe(expression, self.ingest, inline=True)
        transport.subscribe(self.keys.priorities, self.apply_priorities)
        transport.queryable(self.keys.sample, self.serve_sample)
        transport.queryable(self.keys.status, self.serve_status)
        if self.gated:
            self._credits = transport.publisher(self.keys.credits)

    def run(self) -> int:
        """Publish insert credits until `stop`: soon after they change, and every heartbeat anyway."""
        while not self._stop.is_set():
            if self._credits is not None:
                self._credits.put(self.credits())
                self.credits_published += 1
            self.changed.wait(self.CREDIT_HEARTBEAT_S)
            self.changed.clear()
            self._stop.wait(self.CREDIT_EVERY_S)
        return 0

    def credits(self) -> bytes:
        """The credits message now: each worker's share of the headroom, and the next sequence number of each."""
        with self.lock:
            self._excuse_if_learner_gone()
            headroom = self.buffer.limiter.headroom()
            share = _UNLIMITED_SHARE if math.isinf(headroom) else math.ceil(headroom / len(self.workers))
            next_seq = [self.buffer.next_seq.get(w, 0) for w in range(self.n_workers)]
        return self.codec.encode_credits(share, np.array(next_seq, dtype=np.int64))

    def _excuse_if_learner_gone(self) -> None:
        """Start excusing inserts when the learner, having sampled, has been quiet past learner_timeout_s (lock held)."""
        limiter, last = self.buffer.limiter, self._last_request
        if self.learner_timeout_s is None or last is None or limiter.excusing:
            return
        if time.monotonic() - last > self.learner_timeout_s:
            limiter.excusing = True
            self.learner_absences += 1

    def ingest(self, key: str, payload: bytes) -> int:
        """Decode a transitions message and insert it; returns the agent-transitions inserted (0 when dropped)."""
        if self.ingest_delay_s:
            time.sleep(self.ingest_delay_s)
        try:
            batch = self.codec.decode_step_batch(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return 0
        worker = self._key_workers.get(key)
        if worker is None:
            worker = self._worker_of(key)
        with self.lock:
            if self._refused(worker, batch.worker, batch.seq):
                return 0
            inserted = self.buffer.add(batch)
            self.messages += 1
            self.ingested += inserted
        if self.gated:
            self.changed.set()
        return inserted

    def _worker_of(self, key: str) -> int | None:
        """The worker id in a transitions key (None: not one), kept for the next message while there is room."""
        worker = self.keys.transitions_worker(key)
        if worker is not None and len(self._key_workers) < _KNOWN_KEYS:
            self._key_workers[key] = worker
        return worker

    def _refused(self, key_worker: int | None, worker: int, seq: int) -> bool:
        """Count and refuse a batch on another worker's key (None: a key naming no worker), or a seq taken in already."""
        if key_worker != worker:
            self.drops.add("worker")  # a batch must arrive on its own worker's key
            return True
        if 0 < seq < self.buffer.next_seq.get(worker, 0):  # seq 0 again: a restarted worker
            self.drops.add("duplicate")
            return True
        return False

    def serve_sample(self, payload: bytes) -> bytes:
        """Answer a sample request with a batch, or with "not yet"; a bad request gets "not yet" too."""
        try:
            request = self.codec.decode_sample_request(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return self.codec.encode_sample(None, 0)
        with self.lock:
            self._last_request = time.monotonic()
            self.buffer.limiter.excusing = False
            sample = self.buffer.sample(request.batch_size, request.beta)
            if sample is None:
                self.not_ready += 1
            else:
                self.samples_served += 1
        if self.gated and sample is not None:
            self.changed.set()
        return self.codec.encode_sample(sample, request.request_id)

    def serve_status(self, payload: bytes) -> bytes:
        """Answer a sample request on the status key with this shard's ReplayStatus for its batch size (nothing is
        drawn); a bad request gets the status of an empty shard, which no learner samples."""
        try:
            request = self.codec.decode_sample_request(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return self.codec.encode_status(ReplayStatus(mass=0.0, min_q=math.inf, size=0, ready=False), 0)
        with self.lock:
            self._last_request = time.monotonic()
            self.buffer.limiter.excusing = False
            status = self.buffer.status(request.batch_size)
        return self.codec.encode_status(status, request.request_id)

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

    def snapshot(self, folder: str, keep: int = 2) -> dict:
        """Write the buffer to `folder` (sealed), holding the lock only to copy it; older sibling snapshots beyond `keep` go.

        Returns the bytes written and how long ingest and sampling were held, in seconds.
        """
        began = time.perf_counter()
        with self.lock:
            snapshot = capture(self.buffer)
        held = time.perf_counter() - began
        folder = write_snapshot(snapshot, Path(folder))
        nbytes = snapshot.nbytes
        del snapshot
        release_freed_memory()
        siblings = [p for p in folder.parent.iterdir() if p.is_dir() and not p.name.startswith(".")]
        for old in sorted(siblings, key=lambda p: p.stat().st_mtime)[:-keep]:
            if old != folder:
                remove_sealed(old)  # a deletion cut short must not leave a half folder that looks newest
        return {"bytes": nbytes, "held_s": held, "seconds": time.perf_counter() - began}

    def restore(self, folder: str) -> dict:
        """Load a snapshot written by `snapshot` into the (fresh) buffer; returns its stats (SnapshotError if unusable)."""
        snapshot = read_snapshot(Path(folder))
        with self.lock:
            restore(self.buffer, snapshot)
            # what this process took in before the restore is gone with it: the gaps after it count those messages
            self.messages = self.ingested = 0
            self.restored_messages = sum(self.buffer.next_seq.values())
            self.restored_gaps = self.buffer.gaps
            return self.buffer.stats()

    def set_ingest_delay(self, seconds: float) -> None:
        """Make every ingest sleep `seconds` first (0: full speed again)."""
        if not 0.0 <= seconds <= 10.0:
            raise ValueError(f"ingest delay {seconds!r} s: expected 0..10")
        self.ingest_delay_s = float(seconds)

    def stop(self) -> None:
        """Make `run` return."""
        self._stop.set()
        self.changed.set()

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
            "restored_messages": self.restored_messages,
            "restored_gaps": self.restored_gaps,
            **({"credits_published": self.credits_published, "excused": self.buffer.limiter.excused,
                "learner_absences": self.learner_absences} if self.gated else {}),
            "dropped": dict(self.drops.counts),
        }
