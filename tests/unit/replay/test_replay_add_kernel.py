"""ReplayBuffer.add (compiled) against the numpy add path it replaced, state for state, on random lake streams."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields

import numpy as np
import pytest

from distpatrol.config.schema import ReplayConfig
from distpatrol.replay import ReplayBuffer
from distpatrol.testing.replay_batches import StateShape, buffer_contents, random_step_batch
from distpatrol.types import StepBatch

N, H, W, T = 3, 3, 4, 2
SHAPE = StateShape(n_agents=N, height=H, width=W, trail_length=T)


@dataclass(frozen=True)
class Completed:
    """Agent-transitions whose n-step return is complete, with the state references they need."""

    state: np.ndarray
    state_generation: np.ndarray
    next_state: np.ndarray
    next_generation: np.ndarray
    agent: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    discount: np.ndarray
    version: np.ndarray

    def select(self, keep) -> Completed:
        return Completed(*(getattr(self, f.name)[keep] for f in fields(self)))

    @staticmethod
    def concat(parts: list[Completed]) -> Completed:
        return Completed(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Completed)))


class ReferenceBuffer(ReplayBuffer):
    """ReplayBuffer with the vectorized numpy add of before the kernels (NStepStreams, Storage and writer methods)."""

    def add(self, batch: StepBatch) -> int:
        st = self.streams
        ids = st.ids(batch.worker, batch.lakes)
        done = self._check_seq_flush(batch.worker, batch.seq)
        linked = ~np.asarray(batch.first, dtype=bool) & (st.last_slot[ids] >= 0)
        valid = np.asarray(batch.valid, dtype=bool) & linked[:, None]
        self._flush(ids, ~valid, done)
        moved = valid.any(axis=1)
        rows = np.flatnonzero(~linked | moved | batch.state.active.any(axis=1))
        slots, generations, orphans = self._write_states(batch.state, rows)
        self._drop(orphans)
        go = moved[rows]
        if not go.all():
            st.last_slot[ids[rows[~go]]], st.last_generation[ids[rows[~go]]] = slots[~go], generations[~go]
        if go.any():
            self._advance(ids[rows[go]], slots[go], generations[go], batch, rows[go], valid[rows[go]], done)
        return self._insert(done[0] if len(done) == 1 else Completed.concat(done)) if done else 0

    def _check_seq_flush(self, worker, seq):
        expected = self.next_seq.get(worker, 0)
        self.next_seq[worker] = seq + 1
        done = []
        if seq != expected:
            self.gaps += max(0, seq - expected)
            streams = self.streams.worker_streams(worker)
            self._flush(streams, np.ones((len(streams), self.streams.n_agents), dtype=bool), done)
            self.streams.last_slot[streams] = -1
        return done

    def _flush(self, streams, agents, out):
        st = self.streams
        if not st.pending:
            return
        i, a, j = np.nonzero((st.k[streams] > 0) & agents[..., None])
        if len(i):
            s = streams[i]
            out.append(self._complete(s, a, j, st.last_slot[s], st.last_generation[s], st.gamma ** st.k[s, a, j]))

    def _advance(self, streams, slots, generations, batch, rows, valid, out):
        st = self.streams
        r, a = np.nonzero(valid)
        s, row = streams[r], rows[r]
        reward = batch.rewards[row, a].astype(np.float64)
        terminated = batch.terminated[row, a]
        if st.pending:
            self._collect(s, a, reward, terminated, slots[r], generations[r], out)
        now = terminated | (st.n_step == 1)
        if now.any():
            out.append(Completed(
                st.last_slot[s[now]], st.last_generation[s[now]], slots[r[now]], generations[r[now]],
                a[now].astype(np.uint8), batch.actions[row[now], a[now]], reward[now].astype(np.float32),
                np.where(terminated[now], 0.0, st.gamma).astype(np.float32),
                np.full(int(now.sum()), batch.version, dtype=np.int64),
            ))
        later = ~now
        if later.any():
            s, a, row = s[later], a[later], row[later]
            j = st.steps[s] % st.n_step
            st.k[s, a, j] = 1
            st.reward[s, a, j] = reward[later]
            st.slot[s, a, j] = st.last_slot[s]
            st.generation[s, a, j] = st.last_generation[s]
            st.action[s, a, j] = batch.actions[row, a]
            st.version[s, a, j] = batch.version
            st.pending += len(s)
        st.steps[streams] += 1
        st.last_slot[streams], st.last_generation[streams] = slots, generations

    def _collect(self, s, a, reward, terminated, next_slot, next_generation, out):
        st = self.streams
        k = st.k[s, a]
        held = k > 0
        st.reward[s, a] += np.where(held, st.gamma**k * reward[:, None], 0.0)
        k += held
        st.k[s, a] = k
        e, j = np.nonzero(held & ((k == st.n_step) | terminated[:, None]))
        if len(e):
            discount = np.where(terminated[e], 0.0, st.gamma ** k[e, j])
            out.append(self._complete(s[e], a[e], j, next_slot[e], next_generation[e], discount))

    def _complete(self, s, a, j, next_slot, next_generation, discount):
        st = self.streams
        st.k[s, a, j] = 0
        st.pending -= len(s)
        return Completed(
            st.slot[s, a, j], st.generation[s, a, j], next_slot, next_generation, a.astype(np.uint8),
            st.action[s, a, j], st.reward[s, a, j].astype(np.float32), np.asarray(discount, dtype=np.float32),
            st.version[s, a, j],
        )

    @staticmethod
    def _claim(writer, n):
        slots = (writer.cursor + np.arange(n, dtype=np.int64)) % writer.capacity
        writer.cursor += n
        writer.generation[slots] += 1
        return slots

    def _write_states(self, state, rows):
        s = self.storage
        if len(rows) > s.states:
            raise ValueError(f"{len(rows)} states in one batch exceed the state ring of {s.states}")
        slots = self._claim(s.state_writer, len(rows))
        t = s.outgoing[slots]
        found = (t >= 0) & s.live[t] & (s.transitions["ends"][t, 0] == slots[:, None])
        orphans = t[found].astype(np.int64)
        s.outgoing[slots] = -1
        for name in ("idleness", "estimate", "positions", "active", "trail"):
            s.state_records[name][slots] = getattr(state, name)[rows]
        return slots, s.state_writer.generation[slots], orphans

    def _drop(self, slots):
        if len(slots):
            self.storage.size -= int(np.count_nonzero(self.storage.live[slots]))
            self.storage.live[slots] = False
            self.writer.generation[slots] += 1
            self.sampler.remove(slots)
            self.evicted += len(slots)

    def _insert(self, done):
        s = self.storage
        gen = s.state_writer.generation
        done = done.select((gen[done.state] == done.state_generation) & (gen[done.next_state] == done.next_generation))
        overflow = max(0, len(done.state) - self.capacity)
        done = done.select(slice(overflow, None))
        slots = self._claim(self.writer, len(done.state))
        evicted = int(np.count_nonzero(s.live[slots]))
        rec = s.transitions
        rec["ends"][slots, 0], rec["ends"][slots, 1] = done.state, done.next_state
        for name in ("agent", "action", "reward", "discount", "version"):
            rec[name][slots] = getattr(done, name)
        s.live[slots] = True
        s.size += len(slots) - evicted
        s.outgoing[done.state, done.agent] = slots
        self.evicted += overflow + evicted
        self.sampler.add(slots)
        self.limiter.insert(len(slots) + overflow)
        self.inserted += len(slots) + overflow
        return len(slots)


def _assert_same(a: dict, b: dict, step: int) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype and a[key].tobytes() == b[key].tobytes(), f"{key} at add {step}"
        else:
            assert a[key] == b[key], f"{key} at add {step}"


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("capacity", "n_step", "prioritized"), [
    (2, 1, True), (5, 3, True), (12, 2, False), (40, 3, True), (64, 5, False), (400, 4, True), (3000, 3, True),
])
def test_add_matches_the_numpy_reference(seed, capacity, n_step, prioritized):
    """Gaps, restarted workers, new lakes, finished lakes, terminations, recycled states and overflows alike."""
    rng = np.random.default_rng(seed)
    config = ReplayConfig(capacity=capacity, n_step=n_step, min_size=1, prioritized=prioritized)
    shape = dict(n_agents=N, height=H, width=W, trail_length=T, gamma=0.9)
    ours, reference = ReplayBuffer(config, **shape), ReferenceBuffer(config, **shape)
    fleets = [1, 1, 1]  # lakes of each worker
    seqs = [0, 0, 0]
    for step in range(400):
        worker = int(rng.integers(0, 3))
        luck = rng.random()  # now and then a restarted worker, a sequence gap, a new lake, a subset of the lakes
        seq = 0 if luck < 0.02 else seqs[worker] + int(rng.integers(1, 3)) if luck < 0.05 else seqs[worker]
        fleets[worker] = min(fleets[worker] + (luck > 0.95), max(2, ours.storage.states // 3))
        lakes = rng.permutation(fleets[worker])[: rng.integers(1, fleets[worker] + 1) if luck > 0.8 else None]
        batch = random_step_batch(rng, SHAPE, worker, seq, lakes)
        seqs[worker] = seq + 1
        assert ours.add(batch) == reference.add(batch)
        _assert_same(buffer_contents(ours), buffer_contents(reference), step)


def test_a_batch_too_large_for_the_state_ring_changes_no_state_or_record():
    """Raised before any change (the numpy path had flushed the pending transitions of the batch's streams)."""
    config = ReplayConfig(capacity=2, min_size=1, n_step=3)
    rb = ReplayBuffer(config, n_agents=N, height=H, width=W, trail_length=T, gamma=0.9)
    rng = np.random.default_rng(0)
    for seq in range(2):
        batch = random_step_batch(rng, SHAPE, 0, seq, [0])
        rb.add(dataclasses.replace(batch, first=np.array([seq == 0]), valid=np.ones((1, N), bool),
                                   terminated=np.zeros((1, N), bool)))
    assert rb.streams.pending == N
    before = buffer_contents(rb)
    big = dataclasses.replace(random_step_batch(rng, SHAPE, 0, 2, [0, 1, 2]), first=np.zeros(3, bool))
    with pytest.raises(ValueError, match="3 states in one batch exceed the state ring of 2"):
        rb.add(big)
    after = buffer_contents(rb)
    assert after.pop("next_seq") == {0: 3} and after.pop("lake_streams") == {0: [0, 1, 2]}  # as before the kernels
    del before["next_seq"], before["lake_streams"]
    after |= {key: after[key][:1] for key in after if key.startswith("streams.")}  # the new streams are empty
    _assert_same(after, before, 0)
