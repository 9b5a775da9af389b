"""Sharded replay's sampling rule: K = 2 shards draw as one buffer of the same contents, with the same IS weights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from distpatrol.config.schema import ReplayConfig
from distpatrol.replay import ReplayBuffer
from distpatrol.replay.shards import draw, merge, shard_of, split_batch
from distpatrol.types import StepBatch, StepState

N, H, W, T = 2, 4, 5, 3
LAKES, STEPS, BATCH, BETA = 4, 25, 64, 0.6


def _batch(worker: int, seq: int) -> StepBatch:
    """Worker `worker`'s step `seq` of LAKES lakes; each agent-transition's reward is its unique id."""
    shape = (LAKES, N)
    ids = worker * 10_000 + seq * 100 + np.arange(LAKES)[:, None] * N + np.arange(N)
    state = StepState(
        idleness=np.full((LAKES, H, W), seq, dtype=np.uint8), estimate=np.zeros((LAKES, H, W), dtype=np.uint8),
        positions=np.zeros((LAKES, N, 2), dtype=np.int16), active=np.ones(shape, dtype=bool),
        trail=np.full((LAKES, N, T, 2), -1, dtype=np.int16),
    )
    return StepBatch(
        worker=worker, seq=seq, version=0, lakes=np.arange(LAKES), first=np.full(LAKES, seq == 0), state=state,
        actions=np.zeros(shape, np.int8), rewards=ids.astype(np.float32), terminated=np.zeros(shape, bool),
        valid=np.full(shape, seq > 0),
    )


def _buffer(seed: int, prioritized: bool = True) -> ReplayBuffer:
    config = ReplayConfig(capacity=1000, min_size=1, alpha=0.7, prioritized=prioritized)
    return ReplayBuffer(config, n_agents=N, height=H, width=W, trail_length=T, gamma=0.9, seed=seed)


def _priority(ids: np.ndarray) -> np.ndarray:
    """A fixed raw priority per item id: spread over two decades, and worker 1's items heavier than worker 0's."""
    return (ids % 97 + 1) / 10.0 * np.where(ids >= 10_000, 3.0, 1.0)


def _fill(rb: ReplayBuffer, workers) -> None:
    """Worker streams into `rb`, then every live item's priority set from its id."""
    for worker in workers:
        for seq in range(STEPS + 1):
            rb.add(_batch(worker, seq))
    live = np.flatnonzero(rb.storage.live)
    rb.sampler.update(live, _priority(rb.storage.transitions["reward"][live].astype(np.int64)))


@pytest.fixture(scope="module")
def filled():
    """One buffer of both workers' items, and two shards holding worker 0's and worker 1's (shard_of w = w % 2)."""
    union, shards = _buffer(seed=1), [_buffer(seed=2), _buffer(seed=3)]
    _fill(union, (0, 1))
    for k, shard in enumerate(shards):
        _fill(shard, [w for w in (0, 1) if shard_of(w, 2) == k])
    return union, shards


def _ids(sample) -> np.ndarray:
    return sample.reward.astype(np.int64)


def _draw_shards(shards, rng, statuses=None):
    statuses = statuses or [shard.status(BATCH) for shard in shards]
    return draw(statuses, BATCH, BETA, rng, lambda k, n: shards[k].sample(n, BETA))


def _expected(union: ReplayBuffer) -> dict[int, float]:
    """P(i) = q_i / sum q of the one buffer, by item id."""
    live = np.flatnonzero(union.storage.live)
    p = union.sampler.probabilities()[live]
    return dict(zip(union.storage.transitions["reward"][live].astype(np.int64).tolist(), p.tolist()))


def _counts(ids: np.ndarray, order: list[int]) -> np.ndarray:
    index = {item: j for j, item in enumerate(order)}
    return np.bincount([index[i] for i in ids.tolist()], minlength=len(order))


def test_two_shards_sample_items_with_the_distribution_of_one_buffer(filled):
    """2,000 batches of 64 (128,000 draws over 400 items) from two shards and from one buffer of the same contents.

    Chi-square goodness of fit of the sharded draws' item counts against P(i) = q_i / sum q of the
    one buffer, and a chi-square test of homogeneity of the sharded against the one-buffer counts:
    both must keep p >= 0.001 (fixed seed, so the outcome is fixed). The same test rejects
    (p < 1e-6) a split by shard size instead of priority mass, so it has the power to see a wrong split.
    """
    union, shards = filled
    expected = _expected(union)
    order = sorted(expected)
    probabilities = np.array([expected[i] for i in order])
    rng = np.random.default_rng(7)
    sharded = np.concatenate([_ids(_draw_shards(shards, rng)[0]) for _ in range(2_000)])
    single = np.concatenate([_ids(union.sample(BATCH, BETA)) for _ in range(2_000)])
    assert len(order) == 400 and len(sharded) == len(single) == 128_000
    counts = _counts(sharded, order)
    assert stats.chisquare(counts, probabilities * counts.sum()).pvalue >= 1e-3
    assert stats.chi2_contingency(np.stack([counts, _counts(single, order)])).pvalue >= 1e-3

    by_size = [dataclasses.replace(s, mass=float(s.size)) for s in (shard.status(BATCH) for shard in shards)]
    wrong = np.concatenate([_ids(_draw_shards(shards, rng, by_size)[0]) for _ in range(2_000)])
    assert stats.chisquare(_counts(wrong, order), probabilities * len(wrong)).pvalue < 1e-6


def test_importance_weights_equal_the_one_buffers_for_the_same_items(filled):
    """Every item the shards draw carries exactly (bit for bit) the IS weight the one buffer gives it."""
    union, shards = filled
    one = {}
    for _ in range(400):
        sample = union.sample(BATCH, BETA)
        one.update(zip(_ids(sample).tolist(), sample.info.weight.tolist()))
    rng = np.random.default_rng(8)
    seen = 0
    for _ in range(100):
        sample, shard = _draw_shards(shards, rng)
        for item, weight in zip(_ids(sample).tolist(), sample.info.weight.tolist()):
            if item in one:
                assert weight == one[item], item
                seen += 1
        assert sample.info.weight.dtype == np.float32 and sample.info.weight.max() <= 1.0
        assert ((shard == 1) == (_ids(sample) >= 10_000)).all()  # each item's shard is the one holding it
    assert seen > 5_000


def test_uniform_shards_split_by_size_and_weigh_one():
    """With uniform sampling a shard's mass is its size and every weight is 1."""
    shards = [_buffer(seed=2, prioritized=False), _buffer(seed=3, prioritized=False)]
    _fill(shards[0], (0,))
    for seq in range(11):
        shards[1].add(_batch(1, seq))
    statuses = [shard.status(BATCH) for shard in shards]
    assert [(s.mass, s.min_q, s.size) for s in statuses] == [(200.0, 1.0, 200), (80.0, 1.0, 80)]
    sample, shard = _draw_shards(shards, np.random.default_rng(0), statuses)
    assert (sample.info.weight == 1.0).all() and set(shard.tolist()) <= {0, 1}


def test_shards_not_ready_or_silent_sit_the_batch_out(filled):
    union, shards = filled
    statuses = [shard.status(BATCH) for shard in shards]
    not_ready = dataclasses.replace(statuses[1], ready=False)
    for partial in ([statuses[0], None], [statuses[0], not_ready]):
        sample, shard = draw(partial, BATCH, BETA, np.random.default_rng(0), lambda k, n: shards[k].sample(n, BETA))
        assert (shard == 0).all() and len(shard) == BATCH
    assert draw([None, not_ready], BATCH, BETA, np.random.default_rng(0), lambda k, n: shards[k].sample(n, BETA)) is None
    assert draw(statuses, BATCH, BETA, np.random.default_rng(0), lambda k, n: None) is None  # a share that never came


def test_split_batch_counts_add_up_and_skip_massless_shards():
    rng = np.random.default_rng(0)
    counts = np.array([split_batch([1.0, 0.0, 3.0], 64, rng) for _ in range(2_000)])
    assert (counts.sum(axis=1) == 64).all() and (counts[:, 1] == 0).all()
    assert abs(counts[:, 2].mean() / 64 - 0.75) < 0.01
    for bad in ([0.0, 0.0], [-1.0, 2.0], [np.nan, 1.0], [np.inf, 1.0]):
        with pytest.raises(ValueError, match="masses"):
            split_batch(bad, 4, rng)


def test_merge_never_weighs_above_one(filled):
    """A status older than a priority update (a drawn item lighter than the status's q_min) still weighs at most 1."""
    _, shards = filled
    sample = shards[0].sample(8, BETA)
    merged = merge([sample], q_min=float(sample.info.q.min()) * 2.0, beta=BETA)
    assert merged.info.weight.max() == 1.0
