"""ReplayBuffer on scripted lake streams: n-step returns, state recycling, update_if_present, gaps and sizes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from distpatrol.config.schema import ReplayConfig
from distpatrol.replay import ReplayBuffer, state_slots
from distpatrol.types import StepBatch, StepState

N, H, W, T = 2, 4, 5, 3


def _state(ids: np.ndarray) -> StepState:
    """States whose identity is written in every agent's row: positions[..., 0] = id."""
    b = len(ids)
    positions = np.zeros((b, N, 2), dtype=np.int16)
    positions[..., 0] = np.asarray(ids)[:, None]
    return StepState(
        idleness=np.full((b, H, W), 7, dtype=np.uint8), estimate=np.zeros((b, H, W), dtype=np.uint8),
        positions=positions, active=np.ones((b, N), dtype=bool), trail=np.full((b, N, T, 2), -1, dtype=np.int16),
    )


def _batch(seq, ids, *, first=False, rewards=None, terminated=None, valid=None, lakes=None, worker=0, version=3):
    ids = np.asarray(ids)
    b = len(ids)
    shape = (b, N)
    return StepBatch(
        worker=worker, seq=seq, version=version, lakes=np.arange(b) if lakes is None else np.asarray(lakes),
        first=np.full(b, first), state=_state(ids),
        actions=((ids[:, None] + np.arange(N)) % 8).astype(np.int8),  # action encodes (next state, agent)
        rewards=np.zeros(shape, np.float32) if rewards is None else np.asarray(rewards, np.float32),
        terminated=np.zeros(shape, bool) if terminated is None else np.asarray(terminated, bool),
        valid=np.full(shape, not first) if valid is None else np.asarray(valid, bool),
    )


def _buffer(capacity=1000, n_step=1, gamma=0.5, prioritized=True, **replay):
    config = ReplayConfig(capacity=capacity, n_step=n_step, min_size=1, prioritized=prioritized, **replay)
    return ReplayBuffer(config, n_agents=N, height=H, width=W, trail_length=T, gamma=gamma)


def _stored(rb: ReplayBuffer) -> set[tuple]:
    """(start id, next id, agent, action, reward, discount) of every live transition."""
    s = rb.storage
    live = np.flatnonzero(s.live)
    rec = s.transitions[live]
    ids = s.state_records["positions"][:, 0, 0]
    return {
        (int(ids[e[0]]), int(ids[e[1]]), int(a), int(act), round(float(r), 5), round(float(d), 5))
        for e, a, act, r, d in zip(rec["ends"], rec["agent"], rec["action"], rec["reward"], rec["discount"])
    }


def _expected(start_ids, rewards, terminated, valid, n, gamma) -> set[tuple]:
    """Naive n-step transitions of one episode of one lake (state t-1 -> t at step t = 1..len)."""
    out = set()
    steps = len(rewards)
    for t in range(1, steps + 1):
        for a in range(N):
            if not valid[t - 1][a]:
                continue
            ret, k = 0.0, 0
            while True:
                ret += gamma**k * rewards[t - 1 + k][a]
                k += 1
                if terminated[t - 2 + k][a]:
                    discount = 0.0
                    break
                if k == n or t + k > steps or not valid[t - 1 + k][a]:
                    discount = gamma**k
                    break
            action = (start_ids[t] + a) % 8  # the action was sent with state t
            out.add((start_ids[t - 1], start_ids[t - 1 + k], a, action, round(ret, 5), round(discount, 5)))
    return out


@pytest.mark.parametrize("n_step", [1, 2, 3, 5])
def test_n_step_returns_and_discounts_are_exact(n_step):
    """Two lakes; agent 1 of lake 0 terminates, agent 0 stays once; a new episode flushes the rest."""
    gamma, steps = 0.5, 7
    rng = np.random.default_rng(n_step)
    rewards = rng.integers(1, 9, (steps, 2, N)).astype(float)  # (step, lake, agent)
    terminated = np.zeros((steps, 2, N), bool)
    valid = np.ones((steps, 2, N), bool)
    terminated[2, 0, 1] = True  # lake 0 agent 1 ends at step 3
    valid[3:, 0, 1] = False
    valid[4, 0, 0] = False  # lake 0 agent 0 stays at step 5
    ids = lambda t: np.array([t, 100 + t])  # noqa: E731  (state id per lake at time t)
    rb = _buffer(n_step=n_step, gamma=gamma)
    seq = 0
    rb.add(_batch(seq, ids(0), first=True))
    for t in range(1, steps + 1):
        seq += 1
        rb.add(_batch(seq, ids(t), rewards=rewards[t - 1], terminated=terminated[t - 1], valid=valid[t - 1]))
    rb.add(_batch(seq + 1, ids(50), first=True))  # new episodes: pending transitions bootstrap from the last state
    expected = set()
    for lake in range(2):
        start_ids = [int(ids(t)[lake]) for t in range(steps + 1)]
        expected |= _expected(start_ids, rewards[:, lake], terminated[:, lake], valid[:, lake], n_step, gamma)
    assert _stored(rb) == expected
    assert rb.streams.pending == 0
    assert len(rb) == len(expected) == rb.stats()["inserted"]


def test_pending_transitions_wait_for_n_states():
    rb = _buffer(n_step=3, gamma=0.5)
    rb.add(_batch(0, [0], first=True))
    assert rb.add(_batch(1, [1], rewards=[[1, 2]])) == 0
    assert rb.add(_batch(2, [2], rewards=[[1, 2]])) == 0
    assert rb.add(_batch(3, [3], rewards=[[1, 2]])) == 2  # the transitions from state 0 complete
    assert _stored(rb) == {(0, 3, 0, 1, 1.75, 0.125), (0, 3, 1, 2, 3.5, 0.125)}


def test_recycled_states_invalidate_the_transitions_that_reference_them():
    capacity = 8
    rb = _buffer(capacity=capacity, n_step=2)
    ring = state_slots(capacity, N)
    rb.add(_batch(0, [0], first=True))
    rb.add(_batch(1, [1]))
    rb.add(_batch(2, [2]))  # transitions 0 -> 2 (two agents)
    early = rb.sample(2, 1.0)
    for t in range(3, ring + 3):
        rb.add(_batch(t, [t]))
    ids = rb.storage.state_records["positions"][:, 0, 0]
    assert 0 not in ids  # state 0 was recycled ...
    assert all(start != 0 for start, *_ in _stored(rb))  # ... and nothing starting there survived
    slots = np.flatnonzero(rb.storage.live)
    ends = rb.storage.transitions["ends"][slots]
    assert (ids[ends[:, 1]] - ids[ends[:, 0]] == 2).all()  # every live transition still sees its own states
    dead = np.setdiff1d(np.arange(capacity), slots)
    assert (rb.sampler.tree.leaves[dead] == 0).all()
    assert rb.update_priorities(early.info.index, early.info.generation, np.ones(2)) == 0
    assert rb.stats()["evicted"] > 0


def test_a_tiny_state_ring_never_serves_overwritten_states():
    rb = _buffer(capacity=4, n_step=3)  # 3 state slots: pending starts get recycled before completing
    rb.add(_batch(0, [0], first=True))
    for t in range(1, 40):
        rb.add(_batch(t, [t], terminated=[[t % 5 == 0, False]], valid=[[t % 5 != 1, True]]))
        ids = rb.storage.state_records["positions"][:, 0, 0]
        for start, nxt, *_ in _stored(rb):
            assert start in ids and nxt in ids and 0 < nxt - start <= 3


def test_update_if_present_skips_rewritten_slots():
    rb = _buffer(capacity=4, n_step=1)
    rb.add(_batch(0, [0], first=True))
    rb.add(_batch(1, [1]))
    rb.add(_batch(2, [2]))
    sample = rb.sample(4, 0.5)
    assert rb.update_priorities(sample.info.index, sample.info.generation, np.full(4, 2.0)) == 4
    rb.add(_batch(3, [3]))  # overwrites the two oldest slots
    applied = rb.update_priorities(sample.info.index, sample.info.generation, np.full(4, 9.0))
    assert applied == int(np.isin(sample.info.index, [2, 3]).sum())
    with pytest.raises(ValueError):
        rb.update_priorities(sample.info.index, sample.info.generation, np.full(4, np.nan))


def test_sequence_gaps_are_counted_and_break_the_streams():
    rb = _buffer(n_step=1)
    rb.add(_batch(0, [0, 100], first=True))
    rb.add(_batch(1, [1, 101]))
    assert rb.add(_batch(4, [4, 104])) == 0  # seqs 2 and 3 lost: 104 is not linked to 101
    assert rb.gaps == 2
    rb.add(_batch(5, [5, 105]))
    rb.add(_batch(0, [0, 100], worker=1, first=True))  # another worker has its own count
    rb.add(_batch(2, [1, 101], worker=1))
    assert rb.stats()["gaps"] == 3
    starts = {start for start, *_ in _stored(rb)}
    assert starts == {0, 100, 4, 104}
    assert rb.add(_batch(0, [9, 109])) == 0  # worker 0 restarted: no gap counted, nothing linked across
    assert rb.gaps == 3


def test_finished_lakes_store_nothing_and_paused_fleets_stay_linked():
    rb = _buffer(n_step=1)
    rb.add(_batch(0, [0, 100], first=True))
    step = _batch(1, [1, 101], valid=[[True, True], [False, False]])  # every agent of lake 1 stayed
    rb.add(step)
    assert rb.storage.state_writer.cursor == 4
    done = dataclasses.replace(step, seq=2, state=dataclasses.replace(_state([2, 102]), active=np.zeros((2, N), bool)))
    rb.add(done)  # lake 1 finished: its state (no agent active, nothing arriving) is not stored
    assert rb.storage.state_writer.cursor == 5
    assert {start for start, *_ in _stored(rb)} == {0, 1}
    rb.add(_batch(3, [3, 103], valid=[[False, False], [True, True]]))
    assert (101, 103, 0, 7, 0.0, 0.5) in _stored(rb)  # linked to the last stored state of lake 1


def test_sample_shapes_dtypes_and_stats():
    rb = _buffer(n_step=1, prioritized=False)
    assert rb.sample(8, 0.4) is None
    rb.add(_batch(0, [0, 100], first=True))
    rb.add(_batch(1, [1, 101], rewards=[[1, 2], [3, 4]]))
    sample = rb.sample(8, 0.4)
    assert sample.state.idleness.shape == (8, H, W) and sample.next_state.trail.shape == (8, N, T, 2)
    assert sample.agent.dtype == sample.action.dtype == sample.version.dtype == np.int64
    assert sample.reward.dtype == sample.discount.dtype == sample.info.weight.dtype == np.float32
    assert (sample.info.weight == 1).all() and (sample.version == 3).all()
    np.testing.assert_array_equal(sample.next_state.positions[:, 0, 0] - sample.state.positions[:, 0, 0], 1)
    assert rb.stats() == {
        "size": 4, "capacity": 1000, "inserted": 4, "sampled": 8, "gaps": 0, "evicted": 0, "bytes": rb.nbytes,
    }


def test_default_map_costs_under_2_kb_per_transition():
    for capacity in (200_000, 1_000_000):
        rb = ReplayBuffer(ReplayConfig(capacity=capacity), n_agents=4, height=57, width=60, trail_length=10, gamma=0.99)
        assert rb.bytes_per_transition <= 2048
        assert rb.storage.bytes_per_transition <= rb.bytes_per_transition
    assert rb.nbytes < 4 * 10**9  # 10^6 transitions


def test_state_ring_rule():
    assert state_slots(1600, 4) == 425  # capacity / N plus 1/16
    assert state_slots(1, 4) == 2


def test_batches_larger_than_the_ring_are_refused():
    rb = _buffer(capacity=2)
    with pytest.raises(ValueError):
        rb.add(_batch(0, np.arange(5), first=True))


def test_step_batches_pass_through_dataclasses_replace():
    """The bench and workers reuse batches with a new seq: nothing in the buffer keeps the batch object."""
    rb = _buffer(n_step=2)
    first = _batch(0, [0], first=True)
    rb.add(first)
    step = _batch(1, [1], rewards=[[1, 1]])
    for seq in range(1, 6):
        rb.add(dataclasses.replace(step, seq=seq, state=_state([seq])))
    assert len(rb) == 8
