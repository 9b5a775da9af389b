"""Random StepBatches for replay tests and benchmarks, and a buffer's whole contents as plain values."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distpatrol.replay import ReplayBuffer
from distpatrol.types import StepBatch, StepState


@dataclass(frozen=True)
class StateShape:
    """The shape of a lake-step state: fleet size, map size, trail length."""

    n_agents: int
    height: int
    width: int
    trail_length: int


def random_step_batch(rng: np.random.Generator, shape: StateShape, worker: int, seq: int, lakes) -> StepBatch:
    """A batch of `lakes` with random states, flags and rewards (some lakes finished, i.e. no agent active)."""
    b, n = len(lakes), shape.n_agents
    active = rng.random((b, n)) < 0.9
    active[rng.random(b) < 0.05] = False
    state = StepState(
        idleness=rng.integers(0, 256, (b, shape.height, shape.width), dtype=np.uint8),
        estimate=rng.integers(0, 256, (b, shape.height, shape.width), dtype=np.uint8),
        positions=rng.integers(0, 9, (b, n, 2)).astype(np.int16), active=active,
        trail=rng.integers(-1, 9, (b, n, shape.trail_length, 2)).astype(np.int16),
    )
    return StepBatch(
        worker=worker, seq=seq, version=int(rng.integers(0, 1000)), lakes=np.asarray(lakes), first=rng.random(b) < 0.05,
        state=state, actions=rng.integers(-1, 8, (b, n)).astype(np.int8),
        rewards=rng.normal(0.0, 3.0, (b, n)).astype(np.float32), terminated=rng.random((b, n)) < 0.03,
        valid=rng.random((b, n)) < 0.9,
    )


def buffer_contents(rb: ReplayBuffer) -> dict:
    """Everything add, sample and update_priorities may change, as plain values (arrays copied)."""
    st, s = rb.streams, rb.storage
    out = {f"streams.{name}": getattr(st, name)[: st.count].copy() for name in st._GROWN}
    out |= {"lake_streams": {w: t.tolist() for w, t in st.lake_streams.items()}, "pending": st.pending}
    out |= {name: getattr(s, name).copy() for name in ("state_records", "outgoing", "transitions", "live")}
    out |= {"size": s.size, "ring": s.state_writer.generation.copy(), "ring_cursor": s.state_writer.cursor}
    out |= {"generation": rb.writer.generation.copy(), "cursor": rb.writer.cursor}
    sampler = rb.sampler
    if hasattr(sampler, "tree"):
        out |= {"tree": sampler.tree.flat.copy(), "sums": sampler.tree.sums.copy(), "mins": sampler.tree.mins.copy()}
        out |= {"max_priority": sampler.max_priority}
    else:
        out |= {"sampler.live": sampler.live.copy(), "high": sampler.high}
    out |= {name: getattr(rb, name) for name in ("gaps", "inserted", "evicted", "next_seq", "sampled")}
    return out | {"limiter": (rb.limiter.inserted, rb.limiter.sampled)}
