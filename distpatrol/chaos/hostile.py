"""Hostile input: a flood of malformed, forged and replayed messages mixed with valid traffic into a ReplayService."""

from __future__ import annotations

import dataclasses
import itertools
import math
import resource
import time
from collections import Counter
from collections.abc import Iterator

import numpy as np

from distpatrol.bench.replay import POOL, _random_state, _stream
from distpatrol.config.schema import ReplayConfig
from distpatrol.replay.buffer import ReplayBuffer
from distpatrol.replay.service import ReplayService
from distpatrol.replay.snapshot import release_freed_memory
from distpatrol.transport.codec import SCHEMA_VERSION, STEP_HEADER, Codec, Limits, StepHeader
from distpatrol.transport.keys import Keys
from distpatrol.types import StepBatch

#: The kinds of hostile message, on the transitions key unless named priorities_*.
KINDS = (
    "random_bytes", "truncated", "oversized", "deep_nesting", "huge_length", "wrong_dtype", "wrong_shape",
    "nan_reward", "inf_reward", "bad_version", "replayed_seq", "other_worker",
    "priorities_random", "priorities_nan", "priorities_negative", "priorities_wrong_dtype", "priorities_too_many",
)
#: What precedes the nested lists of a deep_nesting message: nothing, a map's "v" key, or its "v": 1 and "k" key.
NESTING_AT = (b"", b"\x81\xa1v", b"\x82\xa1v\x01\xa1k")
#: Added to the sequence numbers of every hostile StepBatch but the replayed ones.
FRESH_SEQ = 2**40
#: Valid messages between two chunks of hostile ones (each chunk is encoded before its clock starts).
CHUNK = 500


def chaos_hostile(
    *, hostile: int = 100_000, valid: int = 100_000, lakes: int = 16, n_agents: int = 4, height: int = 57,
    width: int = 60, trail_length: int = 10, capacity: int = 200_000, seed: int = 0,
) -> dict:
    """Feed a ReplayService `valid` StepBatches in each of four phases: alone, mixed with `hostile` hostile messages,
    mixed with as many empty messages, and mixed with the hostile ones again, each message timed.

    The service's buffer is first filled and wrapped (untimed), so that every phase runs at steady
    state; then the phases take turns, CHUNK valid messages at a time (in a rotating order), so that
    a drift of the machine falls on all alike. The hostile messages, of every kind in KINDS in
    turn, are spread evenly between the mixed phase's valid ones. The empty messages are the
    cheapest refusal there is: their ratio (`floor_rate_ratio`) bounds what any refusal cost could
    reach. Only the ingest calls are timed, each chunk as a whole; messages are encoded chunk by
    chunk before each clock starts. The last phase ("probe") times each call, for the refusal
    times by kind: its clocks are kept out of the rates and ratios.

    Returns:
        Rates of valid agent-transitions per second in each phase and their ratios to the clean one,
        drops by reason and by kind, the mean time of one refusal by kind (inside its call: the caches
        it leaves cold for the next valid message are not in it), crashes (exceptions other than a
        counted drop), whether every hostile message was counted and no item but the valid ones
        reached the buffer, the probe phase's rate ratio (its clocks in it), and the RSS growth from the
        full buffer to the end (each measured between chunks).
    """
    limits = Limits(n_agents=n_agents, height=height, width=width, trail_length=trail_length, max_message_bytes=1 << 20)
    codec = Codec(limits)
    buffer = ReplayBuffer(
        ReplayConfig(capacity=capacity, min_size=64), n_agents=n_agents, height=height, width=width,
        trail_length=trail_length, gamma=0.99,
    )
    keys = Keys("chaos")
    service = ReplayService(buffer, codec, keys)
    rng = np.random.default_rng(seed)
    pool = [_random_state(rng, lakes, n_agents, height, width, trail_length) for _ in range(POOL)]
    stream = _stream(pool, rng, n_agents)
    corpus = _Forger(codec, rng, lakes, n_agents, limits).messages(hostile)  # made first: in memory throughout
    by_kind = Counter(kind for kind, _, _ in corpus)
    _feed(service, stream, math.ceil(buffer.storage.states / lakes) + CHUNK, [])  # the state ring filled and wrapped
    steady_rss = _rss_bytes()
    extras = {"clean": [], "mixed": corpus, "floor": [("empty", keys.transitions(0), b"")] * hostile, "probe": corpus}
    phases = {name: Counter() for name in extras}
    spent = Counter()
    dropped = Counter()
    for turn, done in enumerate(range(0, valid, CHUNK)):
        count = min(CHUNK, valid - done)
        for name in itertools.islice(itertools.cycle(extras), turn % 4, turn % 4 + 4):
            share = extras[name][len(extras[name]) * done // valid : len(extras[name]) * (done + count) // valid]
            drops_before, inserted_before = Counter(service.drops.counts), buffer.inserted
            fed = _feed(service, stream, count, share, spent if name == "probe" else None)
            fed["inserted"] = buffer.inserted - inserted_before
            fed["dropped"] = service.drops.total - drops_before.total()
            if name == "mixed":
                dropped += Counter(service.drops.counts) - drops_before
            phases[name] += fed
    clean, mixed, floor = phases["clean"], phases["mixed"], phases["floor"]
    return {
        "bench": "chaos_hostile",
        "hostile_messages": hostile,
        "valid_messages_per_phase": valid,
        "clean_transitions_per_s": round(clean["transitions"] / clean["seconds"], 1),
        "mixed_transitions_per_s": round(mixed["transitions"] / mixed["seconds"], 1),
        "valid_rate_ratio": _ratio(clean, mixed),
        "floor_rate_ratio": _ratio(clean, floor),
        "probe_rate_ratio": _ratio(clean, phases["probe"]),
        "rejected": mixed["dropped"],
        "all_rejected_and_counted": mixed["dropped"] == hostile and clean["dropped"] == 0,
        "crashes": sum(phase["crashes"] for phase in phases.values()),
        "valid_inserted": mixed["transitions"],
        "valid_expected": mixed["expected"],
        "only_valid_items_in_buffer": mixed["inserted"] == mixed["transitions"],
        "dropped_by_reason": dict(dropped),
        "hostile_by_kind": dict(by_kind),
        "refusal_us_by_kind": {
            kind: round(spent[kind] / count * 1e6, 1) for kind, count in by_kind.items() if count
        },
        "rss_growth_mib": round((_rss_bytes() - steady_rss) / 2**20, 1),
        "message_bytes": clean["bytes"] // max(clean["messages"], 1),
        "lakes": lakes,
        "n_agents": n_agents,
    }


def _ratio(clean: Counter, other: Counter) -> float:
    """Valid agent-transitions per second of a mixed phase over the clean phase's."""
    return round(clean["seconds"] / other["seconds"] * other["transitions"] / clean["transitions"], 3)


def _feed(
    service: ReplayService, batches: Iterator[StepBatch], valid: int, corpus: list, spent: Counter | None = None
) -> Counter:
    """Ingest `valid` batches with the corpus spread evenly between them, timing the ingest calls only.

    The batches are encoded CHUNK at a time, before each chunk's clock starts; `corpus` holds
    (kind, key or "priorities", bytes). Exceptions other than the service's counted drops are crashes.
    `expected` counts the agent-transitions the valid batches complete (none at an episode's start).
    Given `spent`, each call is timed too, and the seconds of the calls that refused messages of each
    kind are added to it.
    """
    codec, keys = service.codec, service.keys
    ingest, apply_priorities, priorities_key = service.ingest, service.apply_priorities, keys.priorities
    out = Counter(seconds=0.0)
    hostile = iter(corpus)
    fed = 0
    clock = time.perf_counter
    while batches_now := list(itertools.islice(batches, min(CHUNK, valid - out["messages"]))):
        chunk = [codec.encode_step_batch(b) for b in batches_now]
        out["expected"] += sum(0 if b.first.all() else int(b.valid.sum()) for b in batches_now)
        share = len(corpus) * (out["messages"] + len(chunk)) // valid - fed
        bad = list(itertools.islice(hostile, share))
        fed += len(bad)
        merged = []
        for i, payload in enumerate(chunk):
            merged.append(("", keys.transitions(0), payload))
            merged += bad[len(bad) * i // len(chunk) : len(bad) * (i + 1) // len(chunk)]
        transitions = crashes = 0
        start = clock()
        for kind, target, data in merged:
            if spent is not None:
                began = clock()
            try:
                if target == "priorities":
                    apply_priorities(priorities_key, data)
                else:
                    transitions += ingest(target, data)
            except Exception:  # noqa: BLE001 - a crash of the receiver is what this counts
                crashes += 1
            if spent is not None and kind:
                spent[kind] += clock() - began
        out["seconds"] += clock() - start
        out["transitions"] += transitions
        out["crashes"] += crashes
        out["messages"] += len(chunk)
        out["bytes"] += sum(map(len, chunk))
    return out


class _Forger:
    """Builds hostile messages of every kind from valid StepBatches and priority updates."""

    def __init__(self, codec: Codec, rng: np.random.Generator, lakes: int, n_agents: int, limits: Limits):
        self.codec, self.rng, self.limits, self.n = codec, rng, limits, n_agents
        pool = [_random_state(rng, lakes, n_agents, limits.height, limits.width, limits.trail_length)]
        self.batches = list(itertools.islice(_stream(pool, rng, n_agents), 1, 9))  # seqs 1..8: replays of sent ones
        self.keys = Keys("chaos")

    def messages(self, count: int) -> list[tuple[str, str, bytes]]:
        """`count` (kind, target key or "priorities", bytes), cycling through KINDS."""
        made = {kind: [self.make(kind) for _ in range(8)] for kind in KINDS}
        return [(kind, *made[kind][i // len(KINDS) % 8]) for i, kind in zip(range(count), itertools.cycle(KINDS))]

    def make(self, kind: str) -> tuple[str, bytes]:
        rng, codec, key = self.rng, self.codec, self.keys.transitions(0)
        batch = self.batches[int(rng.integers(len(self.batches)))]
        if kind != "replayed_seq":  # sequence numbers not taken in yet: refused for what they are, not as replays
            batch = dataclasses.replace(batch, seq=batch.seq + FRESH_SEQ)
        valid = codec.encode_step_batch(batch)
        if kind == "random_bytes":
            return key, rng.bytes(int(rng.integers(0, 4096)))
        if kind == "truncated":
            return key, valid[: int(rng.integers(0, len(valid)))]
        if kind == "oversized":
            return key, valid + bytes(self.limits.max_message_bytes)
        if kind == "deep_nesting":  # at the top, where the version belongs, or where the kind does
            depth = int(rng.integers(1100, 5000))  # past msgpack's nesting limit (1024)
            return key, NESTING_AT[int(rng.integers(len(NESTING_AT)))] + b"\x91" * depth + b"\x00"
        if kind == "huge_length":
            return key, b"\xc6\xff\xff\xff\xf0" + rng.bytes(64)  # a bin declaring ~4 GiB
        if kind == "wrong_dtype":  # as long as rewards (float32 on the wire) sent as float64 would make it
            return key, valid + bytes(4 * batch.rewards.size)
        if kind == "wrong_shape":  # a header naming an agent too many
            return key, _reheaded(valid, n_agents=self.n + 1)
        if kind in ("nan_reward", "inf_reward"):
            rewards = batch.rewards.copy()
            rewards.flat[int(rng.integers(rewards.size))] = np.nan if kind == "nan_reward" else np.inf
            return key, codec.encode_step_batch(dataclasses.replace(batch, rewards=rewards))
        if kind == "bad_version":
            return key, _reheaded(valid, schema=SCHEMA_VERSION + 1)
        if kind == "replayed_seq":
            return key, valid
        if kind == "other_worker":
            return key, codec.encode_step_batch(dataclasses.replace(batch, worker=1))
        index, generation = np.arange(64), np.zeros(64, np.int64)
        if kind == "priorities_random":
            return "priorities", rng.bytes(int(rng.integers(0, 2048)))
        if kind == "priorities_nan":
            return "priorities", codec.encode_priorities(index, generation, np.full(64, np.nan))
        if kind == "priorities_negative":
            return "priorities", codec.encode_priorities(index, generation, -np.ones(64))
        if kind == "priorities_wrong_dtype":  # as short as priorities (float64 on the wire) sent as float32 make it
            good = codec.encode_priorities(index, generation, np.ones(64))
            return "priorities", good[: len(good) - 4 * 64]
        if kind == "priorities_too_many":
            many = np.arange(self.limits.max_sample + 1)
            return "priorities", codec.encode_priorities(many, many, np.ones(len(many)))
        raise ValueError(f"unknown hostile kind {kind!r}")


def _reheaded(frame: bytes, **changes) -> bytes:
    """A StepBatch frame with fields of its header (codec.StepHeader) changed."""
    header = StepHeader._make(STEP_HEADER.unpack_from(frame))._replace(**changes)
    return STEP_HEADER.pack(*header) + frame[STEP_HEADER.size :]


def _rss_bytes() -> int:
    """Resident set size of this process now (Linux /proc), else the peak; the heap freed so far handed back first.

    Without that, the encoded chunks that the C library keeps after they are freed would count as growth.
    """
    release_freed_memory()
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize()
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
