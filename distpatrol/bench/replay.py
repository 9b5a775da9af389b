"""Replay throughput: batched inserts and sample + priority-update cycles, against cpprb's PrioritizedReplayBuffer."""

from __future__ import annotations

import dataclasses
import gc
import time
from collections.abc import Iterator
from importlib import metadata

import numpy as np

from distpatrol.config.schema import ReplayConfig
from distpatrol.replay import ReplayBuffer
from distpatrol.types import StepBatch, StepState

#: Distinct synthetic lake states cycled through (enough to defeat caches, few enough to build fast).
POOL = 8
#: Steps per synthetic episode: every lake restarts (a `first` state, no transitions) this often.
EPISODE_STEPS = 150
#: Importance-sampling exponent of every benchmarked draw.
BETA = 0.4


def bench_replay(
    *, capacity: int = 200_000, batch_size: int = 64, height: int = 57, width: int = 60, n_agents: int = 4,
    seconds_per_phase: float = 4.0, lakes: int = 16, trail_length: int = 10, seed: int = 0,
) -> dict:
    """Measure our ReplayBuffer and cpprb on the same synthetic StepBatches of `lakes` x `n_agents`.

    Each phase runs for `seconds_per_phase`: inserts of whole StepBatches (agent-transitions/s),
    then, on a buffer filled to capacity, sample batches of `batch_size`, each followed by a
    priority update of the batch (cycles/s). cpprb stores what a flat transition buffer must: both
    states' idleness and estimate planes, positions, trails and activity per agent-transition.

    Returns:
        Our figures, the peer's, and ratio_vs_peer (ours / peer); the peer is "unavailable", with
        the reason, when cpprb cannot be imported.
    """
    rng = np.random.default_rng(seed)
    pool = [_random_state(rng, lakes, n_agents, height, width, trail_length) for _ in range(POOL)]
    config = ReplayConfig(capacity=capacity, min_size=batch_size, alpha=0.2, eps=1e-6)
    ours = ReplayBuffer(config, n_agents=n_agents, height=height, width=width, trail_length=trail_length, gamma=0.99)
    result = _measure(_Ours(ours), _stream(pool, rng, n_agents), rng, batch_size, seconds_per_phase)
    del ours
    gc.collect()
    try:
        peer_buffer = _Cpprb(config, n_agents, height, width, trail_length)
    except ImportError as exc:
        peer, ratio = {"name": "cpprb", "version": None, "unavailable": f"cannot import cpprb: {exc}"}, None
    else:
        peer = {"name": "cpprb.PrioritizedReplayBuffer", "version": metadata.version("cpprb")}
        peer |= _measure(peer_buffer, _stream(pool, rng, n_agents), rng, batch_size, seconds_per_phase)
        peer["note"] = "bytes_per_transition counts its stored fields, not its priority trees"
        del peer_buffer
        gc.collect()
        ratio = {
            "insert": round(result["insert_per_s"] / peer["insert_per_s"], 2),
            "sample": round(result["sample_per_s"] / peer["sample_per_s"], 2),
        }
    return {
        "bench": "replay",
        **result,
        "capacity": capacity,
        "batch_size": batch_size,
        "lakes": lakes,
        "n_agents": n_agents,
        "map_shape": [height, width],
        "seconds_per_phase": seconds_per_phase,
        "peer": peer,
        "ratio_vs_peer": ratio,
    }


def _measure(replay, batches: Iterator[StepBatch], rng: np.random.Generator, batch_size: int, seconds: float) -> dict:
    """Insert for `seconds`, top the buffer up to capacity untimed, then sample + update for `seconds`."""
    inserted, t0 = 0, time.perf_counter()
    while (insert_s := time.perf_counter() - t0) < seconds:
        inserted += replay.add(next(batches))
    topped = 0
    while len(replay) < replay.capacity and topped < 3 * replay.capacity:
        topped += replay.add(next(batches))
    cycles, t0 = 0, time.perf_counter()
    while (sample_s := time.perf_counter() - t0) < seconds:
        replay.sample_and_update(batch_size, rng)
        cycles += 1
    return {
        "insert_per_s": round(inserted / insert_s, 1),
        "sample_per_s": round(cycles / sample_s, 1),
        "bytes_per_transition": round(replay.bytes_per_transition, 1),
    }


def _random_state(rng: np.random.Generator, lakes: int, n: int, h: int, w: int, t: int) -> StepState:
    """A StepState of `lakes` lakes with random planes, cells and trails, every agent active."""
    return StepState(
        idleness=rng.integers(0, 256, (lakes, h, w), dtype=np.uint8),
        estimate=rng.integers(0, 256, (lakes, h, w), dtype=np.uint8),
        positions=rng.integers(0, min(h, w), (lakes, n, 2)).astype(np.int16),
        active=np.ones((lakes, n), dtype=bool),
        trail=rng.integers(0, min(h, w), (lakes, n, t, 2)).astype(np.int16),
    )


def _stream(pool: list[StepState], rng: np.random.Generator, n: int) -> Iterator[StepBatch]:
    """Endless StepBatches of one worker: episodes of EPISODE_STEPS steps over the pooled states."""
    lakes = len(pool[0].active)
    shape = (lakes, n)
    template = StepBatch(
        worker=0, seq=0, version=1, lakes=np.arange(lakes), first=np.zeros(lakes, dtype=bool), state=pool[0],
        actions=rng.integers(0, 8, shape).astype(np.int8), rewards=rng.random(shape, dtype=np.float32),
        terminated=np.zeros(shape, dtype=bool), valid=np.ones(shape, dtype=bool),
    )
    starts = np.ones(lakes, dtype=bool)
    seq = 0
    while True:
        first = starts if seq % EPISODE_STEPS == 0 else template.first
        yield dataclasses.replace(template, seq=seq, first=first, state=pool[seq % len(pool)])
        seq += 1


class _Ours:
    """Our ReplayBuffer behind the bench's four calls."""

    def __init__(self, buffer: ReplayBuffer):
        self.buffer = buffer
        self.capacity = buffer.capacity
        self.bytes_per_transition = buffer.bytes_per_transition

    def add(self, batch: StepBatch) -> int:
        return self.buffer.add(batch)

    def __len__(self) -> int:
        return len(self.buffer)

    def sample_and_update(self, batch_size: int, rng: np.random.Generator) -> None:
        sample = self.buffer.sample(batch_size, BETA)
        self.buffer.update_priorities(sample.info.index, sample.info.generation, rng.random(batch_size))


class _Cpprb:
    """cpprb's PrioritizedReplayBuffer fed the same StepBatches, one flat row per agent-transition."""

    def __init__(self, config: ReplayConfig, n: int, h: int, w: int, t: int):
        from cpprb import PrioritizedReplayBuffer

        state = {
            "idleness": {"shape": (h, w), "dtype": np.uint8},
            "estimate": {"shape": (h, w), "dtype": np.uint8},
            "positions": {"shape": (n, 2), "dtype": np.int16},
            "active": {"shape": (n,), "dtype": np.bool_},
            "trail": {"shape": (n, t, 2), "dtype": np.int16},
        }
        fields = state | {f"next_{k}": v for k, v in state.items()} | {
            "agent": {"dtype": np.int64}, "action": {"dtype": np.int64}, "reward": {"dtype": np.float32},
            "discount": {"dtype": np.float32}, "version": {"dtype": np.int64},
        }
        self.buffer = PrioritizedReplayBuffer(config.capacity, fields, alpha=config.alpha, eps=config.eps)
        self.capacity = config.capacity
        self.state_fields = tuple(state)
        self.bytes_per_transition = sum(
            np.dtype(v["dtype"]).itemsize * int(np.prod(v.get("shape", 1))) for v in fields.values()
        )
        self.previous: StepState | None = None
        self.gamma = 0.99

    def add(self, batch: StepBatch) -> int:
        """Expand the lakes' states to one row per valid agent-transition, as a flat buffer must."""
        previous, self.previous = self.previous, batch.state
        if previous is None or batch.first.all():
            return 0
        lake, agent = np.nonzero(batch.valid & ~batch.first[:, None])
        rows = {name: getattr(previous, name)[lake] for name in self.state_fields}
        rows |= {f"next_{name}": getattr(batch.state, name)[lake] for name in self.state_fields}
        self.buffer.add(
            **rows, agent=agent, action=batch.actions[lake, agent], reward=batch.rewards[lake, agent],
            discount=np.where(batch.terminated[lake, agent], 0.0, self.gamma),
            version=np.full(len(lake), batch.version),
        )
        return len(lake)

    def __len__(self) -> int:
        return self.buffer.get_stored_size()

    def sample_and_update(self, batch_size: int, rng: np.random.Generator) -> None:
        sample = self.buffer.sample(batch_size, BETA)
        self.buffer.update_priorities(sample["indexes"], rng.random(batch_size))
