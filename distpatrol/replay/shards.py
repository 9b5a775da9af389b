"""Sharded replay's sampling rule: a batch split across K shards by priority mass, and weighted as one buffer of their union."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from distpatrol.replay.samplers import importance_weights
from distpatrol.types import ReplayStatus, Sample, SampleInfo, StepState


def shard_of(worker: int, shards: int) -> int:
    """The shard that worker `worker` writes to (worker w: shard w % K).

    Examples:
        >>> [shard_of(w, 2) for w in range(5)]
        [0, 1, 0, 1, 0]
    """
    return worker % shards


def split_batch(masses: Sequence[float], batch_size: int, rng: np.random.Generator) -> np.ndarray:
    """How many of a batch each shard draws: multinomial on mass / total mass, so each draw is one of the union's.

    With P_k(i) = q_i / M_k inside shard k and shard k chosen with probability M_k / M, a draw is
    item i with probability q_i / M, as from one buffer of every shard's items. Invariant: the
    counts sum to `batch_size` and a shard without mass gets none.

    Raises:
        ValueError: when a mass is negative or not finite, or every mass is 0.

    Examples:
        >>> split_batch([0.0, 3.0], 4, np.random.default_rng(0)).tolist()
        [0, 4]
    """
    masses = np.asarray(masses, dtype=np.float64)
    if not (np.isfinite(masses).all() and (masses >= 0.0).all() and masses.sum() > 0.0):
        raise ValueError(f"shard masses must be finite, >= 0 and not all 0, got {masses.tolist()}")
    counts = rng.multinomial(batch_size, masses / masses.sum())
    assert counts.sum() == batch_size and not counts[masses == 0.0].any(), counts
    return counts


def draw(
    statuses: Sequence[ReplayStatus | None], batch_size: int, beta: float, rng: np.random.Generator,
    ask: Callable[[int, int], Sample | None],
) -> tuple[Sample, np.ndarray] | None:
    """A batch drawn across the shards as from one buffer of their union, and the shard of each item.

    The shards that took part are those with a status (not None) that are ready and hold mass;
    the batch is split between them by `split_batch`, `ask(shard, count)` draws each share, and
    `merge` joins them. None when no shard takes part or a share does not come (`ask` gave None).
    """
    part = [k for k, status in enumerate(statuses) if status is not None and status.ready and status.mass > 0.0]
    if not part:
        return None
    samples, shard = [], []
    for k, count in zip(part, split_batch([statuses[k].mass for k in part], batch_size, rng)):
        if count:
            sample = ask(k, int(count))
            if sample is None:
                return None
            samples.append(sample)
            shard.append(np.full(count, k, dtype=np.int64))
    return merge(samples, min(statuses[k].min_q for k in part), beta), np.concatenate(shard)


def merge(samples: Sequence[Sample], q_min: float, beta: float) -> Sample:
    """The shards' samples as one batch (in order), with the IS weights one buffer of their union gives them.

    One buffer weighs item i by (q_i / q_min)^-beta with q_min the smallest mass it holds
    (PrioritizedSampler); here q_min is the smallest over the shards that took part, and never
    above a drawn item's mass, so no weight exceeds 1.
    """
    info = [s.info for s in samples]
    q = np.concatenate([i.q for i in info])
    q_min = min(float(q_min), float(q.min()))

    def cat(name: str, of=samples) -> np.ndarray:
        return np.concatenate([getattr(s, name) for s in of])

    def states(name: str) -> StepState:
        parts = [getattr(s, name) for s in samples]
        return StepState(*(cat(f, parts) for f in ("idleness", "estimate", "positions", "active", "trail")))

    return Sample(
        info=SampleInfo(
            index=cat("index", info), generation=cat("generation", info), weight=importance_weights(q, q_min, beta), q=q
        ),
        state=states("state"), next_state=states("next_state"), agent=cat("agent"), action=cat("action"),
        reward=cat("reward"), discount=cat("discount"), version=cat("version"),
    )
