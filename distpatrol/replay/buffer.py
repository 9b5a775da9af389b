"""ReplayBuffer: storage, sampler, writer and rate limiter composed, with n-step returns over lake streams."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from distpatrol.config.schema import ReplayConfig
from distpatrol.replay.rate_limiter import RateLimiter
from distpatrol.replay.samplers import PrioritizedSampler, Sampler, UniformSampler
from distpatrol.replay.storage import Storage
from distpatrol.replay.writers import RoundRobinWriter
from distpatrol.types import Sample, SampleInfo, StepBatch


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

    def __len__(self) -> int:
        return len(self.state)

    def select(self, keep: np.ndarray) -> Completed:
        """The transitions where `keep` (a mask or index)."""
        return Completed(*(getattr(self, f.name)[keep] for f in fields(self)))

    @staticmethod
    def concat(parts: list[Completed]) -> Completed:
        """All the transitions of `parts`, in order."""
        return Completed(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Completed)))


class NStepStreams:
    """Pending n-step transitions of every lake stream (worker, lake), as arrays (streams, N, n).

    Agent a's transition from state t collects r_{t+1} + gamma r_{t+2} + ... over k <= n steps and
    completes with next state t + k and discount gamma^k when k reaches n; with discount 0 when
    the agent terminates; and, bootstrapping from the stream's last state with gamma^k, when the
    agent has no transition in a batch (it stopped, e.g. truncated), when the stream starts a new
    episode, or when the stream breaks (a sequence gap or a restarted worker). With n = 1 nothing
    is ever pending.
    """

    _GROWN = ("last_slot", "last_generation", "steps", "k", "slot", "generation", "action", "version", "reward")

    def __init__(self, n_agents: int, n_step: int, gamma: float):
        self.n_agents, self.n_step, self.gamma = n_agents, n_step, float(gamma)
        self.lake_streams: dict[int, np.ndarray] = {}
        """worker -> stream id of each of its lakes (-1: not seen yet)."""
        self.count = 0
        self.pending = 0
        """Occupied pending entries over all streams."""
        self.last_slot = np.zeros(0, dtype=np.int64)
        """State slot of each stream's last stored state (-1: none, the next state starts afresh)."""
        self.last_generation = np.zeros(0, dtype=np.int64)
        self.steps = np.zeros(0, dtype=np.int64)
        """Transition batches seen by each stream, which picks the pending slot of a new transition."""
        shape = (0, n_agents, n_step)
        self.k = np.zeros(shape, dtype=np.int64)
        """Steps collected by each pending transition (0: the entry is empty)."""
        self.slot = np.zeros(shape, dtype=np.int64)
        self.generation = np.zeros(shape, dtype=np.int64)
        self.action = np.zeros(shape, dtype=np.int8)
        self.version = np.zeros(shape, dtype=np.int64)
        self.reward = np.zeros(shape, dtype=np.float64)

    def ids(self, worker: int, lakes: np.ndarray) -> np.ndarray:
        """Stream ids of `lakes` of `worker`, creating the unseen ones."""
        lakes = np.asarray(lakes, dtype=np.int64)
        table = self.lake_streams.get(worker, np.zeros(0, dtype=np.int64))
        if len(lakes) and lakes.max() >= len(table):
            table = np.concatenate([table, np.full(lakes.max() + 1 - len(table), -1, dtype=np.int64)])
            self.lake_streams[worker] = table
        ids = table[lakes]
        if (ids < 0).any():
            new = np.unique(lakes[ids < 0])
            table[new] = np.arange(self.count, self.count + len(new))
            self._grow(self.count + len(new))
            ids = table[lakes]
        return ids

    def _grow(self, count: int) -> None:
        """Make room for `count` streams (doubling the arrays when full)."""
        if count > len(self.last_slot):
            size = max(count, 2 * len(self.last_slot), 16)
            for name in self._GROWN:
                old = getattr(self, name)
                new = np.zeros((size, *old.shape[1:]), dtype=old.dtype)
                new[: len(old)] = old
                setattr(self, name, new)
            self.last_slot[self.count :] = -1
        self.count = count

    def worker_streams(self, worker: int) -> np.ndarray:
        """Stream ids of every lake seen from `worker`."""
        table = self.lake_streams.get(worker, np.zeros(0, dtype=np.int64))
        return table[table >= 0]

    def flush(self, streams: np.ndarray, agents: np.ndarray, out: list[Completed]) -> None:
        """Complete, into `out`, the pending transitions of `agents` ((len(streams), N) mask) from the last states."""
        if not self.pending:
            return
        i, a, j = np.nonzero((self.k[streams] > 0) & agents[..., None])
        if len(i):
            s = streams[i]
            discount = self.gamma ** self.k[s, a, j]
            out.append(self._complete(s, a, j, self.last_slot[s], self.last_generation[s], discount))

    def advance(
        self, streams: np.ndarray, slots: np.ndarray, generations: np.ndarray, batch: StepBatch,
        rows: np.ndarray, valid: np.ndarray, out: list[Completed],
    ) -> None:
        """Take the transitions of batch rows `rows` (streams `streams`, new states in `slots`) into `out` or pending.

        Args:
            streams: (R,) stream ids with a previous state.
            slots, generations: (R,) where the rows' new states were stored.
            batch: the StepBatch.
            rows: (R,) rows of the batch.
            valid: (R, N) the agent transitions that exist.
            out: receives the transitions this step completes (k = n, or the agent terminated).
        """
        r, a = np.nonzero(valid)
        s, row = streams[r], rows[r]
        reward = batch.rewards[row, a].astype(np.float64)
        terminated = batch.terminated[row, a]
        if self.pending:
            self._collect(s, a, reward, terminated, slots[r], generations[r], out)
        now = terminated | (self.n_step == 1)
        if now.any():
            out.append(
                Completed(
                    state=self.last_slot[s[now]], state_generation=self.last_generation[s[now]],
                    next_state=slots[r[now]], next_generation=generations[r[now]], agent=a[now].astype(np.uint8),
                    action=batch.actions[row[now], a[now]], reward=reward[now].astype(np.float32),
                    discount=np.where(terminated[now], 0.0, self.gamma).astype(np.float32),
                    version=np.full(int(now.sum()), batch.version, dtype=np.int64),
                )
            )
        later = ~now
        if later.any():
            s, a, row = s[later], a[later], row[later]
            j = self.steps[s] % self.n_step
            self.k[s, a, j] = 1
            self.reward[s, a, j] = reward[later]
            self.slot[s, a, j] = self.last_slot[s]
            self.generation[s, a, j] = self.last_generation[s]
            self.action[s, a, j] = batch.actions[row, a]
            self.version[s, a, j] = batch.version
            self.pending += len(s)
        self.steps[streams] += 1
        self.restart(streams, slots, generations)

    def _collect(self, s, a, reward, terminated, next_slot, next_generation, out: list[Completed]) -> None:
        """Add this step's reward to the older pending entries of agents (s, a); complete those that are done."""
        k = self.k[s, a]
        held = k > 0
        self.reward[s, a] += np.where(held, self.gamma**k * reward[:, None], 0.0)
        k += held
        self.k[s, a] = k
        e, j = np.nonzero(held & ((k == self.n_step) | terminated[:, None]))
        if len(e):
            discount = np.where(terminated[e], 0.0, self.gamma ** k[e, j])
            out.append(self._complete(s[e], a[e], j, next_slot[e], next_generation[e], discount))

    def restart(self, streams: np.ndarray, slots: np.ndarray, generations: np.ndarray) -> None:
        """Make new states the last states of `streams`."""
        self.last_slot[streams] = slots
        self.last_generation[streams] = generations

    def forget(self, streams: np.ndarray) -> None:
        """Drop the last states of `streams`, so their next transitions are not linked to them."""
        self.last_slot[streams] = -1

    def _complete(self, s, a, j, next_slot, next_generation, discount) -> Completed:
        """Empty the pending entries (s, a, j) and return them as transitions ending at `next_slot`."""
        self.k[s, a, j] = 0
        self.pending -= len(s)
        return Completed(
            state=self.slot[s, a, j], state_generation=self.generation[s, a, j],
            next_state=next_slot, next_generation=next_generation, agent=a.astype(np.uint8),
            action=self.action[s, a, j], reward=self.reward[s, a, j].astype(np.float32),
            discount=np.asarray(discount, dtype=np.float32), version=self.version[s, a, j],
        )


class ReplayBuffer:
    """Prioritized (or uniform) replay of agent-transitions whose observations are rebuilt from shared states.

    Workers' StepBatches go in with `add`; the learner takes `sample`s, renders their states with
    `distpatrol.env.observations.build_agent_observations` and writes priorities back with
    `update_priorities(info.index, info.generation, p)`, which skips slots rewritten since.

    Examples:
        >>> from distpatrol.config.schema import ReplayConfig
        >>> rb = ReplayBuffer(ReplayConfig(capacity=1000, min_size=1), n_agents=4, height=57, width=60,
        ...                   trail_length=10, gamma=0.99)
        >>> rb.bytes_per_transition < 2048
        True
        >>> rb.sample(64, beta=0.4) is None  # empty: not yet
        True
    """

    def __init__(
        self, config: ReplayConfig, *, n_agents: int, height: int, width: int, trail_length: int,
        gamma: float, seed: int = 0,
    ):
        """Args:
        config: the replay section (capacity, priorities, rate limiting, n_step).
        n_agents, height, width, trail_length: the shape of the stored states.
        gamma: discount factor of the n-step returns.
        seed: seed of the sampling draws.
        """
        self.config = config
        self.capacity = config.capacity
        self.storage = Storage(
            config.capacity, n_agents=n_agents, height=height, width=width, trail_length=trail_length
        )
        self.sampler: Sampler = (
            PrioritizedSampler(config.capacity, alpha=config.alpha, eps=config.eps)
            if config.prioritized
            else UniformSampler(config.capacity)
        )
        self.writer = RoundRobinWriter(config.capacity)
        self.limiter = RateLimiter(
            min_size=config.min_size, samples_per_insert=config.samples_per_insert, error_buffer=config.error_buffer
        )
        self.streams = NStepStreams(n_agents, config.n_step, gamma)
        self.rng = np.random.default_rng(seed)
        self.next_seq: dict[int, int] = {}
        self.gaps = 0
        """Sequence numbers missing from the workers' batches, summed over workers."""
        self.inserted = 0
        self.sampled = 0
        self.evicted = 0
        """Transitions dropped: overwritten while live, or orphaned by a recycled state."""

    def __len__(self) -> int:
        """Live transitions held."""
        return self.storage.size

    # ------------------------------------------------------------------ writing
    def add(self, batch: StepBatch) -> int:
        """Store a worker's StepBatch and insert the agent-transitions it completes.

        Does not consult the rate limiter: callers gate their env steps with `can_insert`.

        Returns:
            Agent-transitions inserted.
        """
        streams = self.streams
        ids = streams.ids(batch.worker, batch.lakes)
        done = self._check_seq(batch.worker, batch.seq)
        linked = ~np.asarray(batch.first, dtype=bool) & (streams.last_slot[ids] >= 0)
        valid = np.asarray(batch.valid, dtype=bool) & linked[:, None]
        streams.flush(ids, ~valid, done)
        moved = valid.any(axis=1)
        # a finished lake waiting for its reset (no transition in, no active agent) adds nothing to store
        rows = np.flatnonzero(~linked | moved | batch.state.active.any(axis=1))
        slots, generations, orphans = self.storage.write_states(batch.state, rows)
        self._drop(orphans)
        go = moved[rows]
        if not go.all():
            fresh = ~go
            streams.restart(ids[rows[fresh]], slots[fresh], generations[fresh])
        if go.any():
            streams.advance(ids[rows[go]], slots[go], generations[go], batch, rows[go], valid[rows[go]], done)
        return self._insert(done[0] if len(done) == 1 else Completed.concat(done)) if done else 0

    def _check_seq(self, worker: int, seq: int) -> list[Completed]:
        """Count missing sequence numbers; a gap or a restarted worker breaks its streams (flushed, unlinked)."""
        expected = self.next_seq.get(worker, 0)
        self.next_seq[worker] = seq + 1
        done: list[Completed] = []
        if seq != expected:
            self.gaps += max(0, seq - expected)
            streams = self.streams.worker_streams(worker)
            self.streams.flush(streams, np.ones((len(streams), self.streams.n_agents), dtype=bool), done)
            self.streams.forget(streams)
        return done

    def _insert(self, done: Completed) -> int:
        """Write the completed transitions whose states are still stored, oldest first."""
        storage = self.storage
        alive = storage.states_alive(done.state, done.state_generation)
        alive &= storage.states_alive(done.next_state, done.next_generation)
        if not alive.all():
            done = done.select(alive)
        overflow = max(0, len(done) - self.capacity)
        if overflow:
            done = done.select(slice(overflow, None))
        slots = self.writer.claim(len(done))
        self.evicted += overflow + storage.write_transitions(
            slots, state=done.state, next_state=done.next_state, agent=done.agent, action=done.action,
            reward=done.reward, discount=done.discount, version=done.version,
        )
        self.sampler.add(slots)
        self.limiter.insert(len(done) + overflow)
        self.inserted += len(done) + overflow
        return len(done)

    def _drop(self, slots: np.ndarray) -> None:
        """Invalidate live transitions `slots`: never sampled again, and stale for priority updates."""
        if len(slots):
            self.storage.invalidate(slots)
            self.writer.invalidate(slots)
            self.sampler.remove(slots)
            self.evicted += len(slots)

    def can_insert(self, n: int) -> bool:
        """Whether the rate limiter lets `n` more transitions in now."""
        return self.limiter.can_insert(n)

    # ------------------------------------------------------------------ reading
    def sample(self, batch_size: int, beta: float) -> Sample | None:
        """A batch of transitions with IS weights for `beta`, or None while min_size or the ratio say wait."""
        if not len(self) or not self.limiter.can_sample(batch_size):
            return None
        index, weight = self.sampler.sample(batch_size, beta, self.rng)
        self.limiter.sample(batch_size)
        self.sampled += batch_size
        records, state, next_state = self.storage.read(index)
        return Sample(
            info=SampleInfo(index=index, generation=self.writer.generation[index], weight=weight),
            state=state,
            next_state=next_state,
            agent=records["agent"],
            action=records["action"],
            reward=records["reward"],
            discount=records["discount"],
            version=records["version"],
        )

    def update_priorities(self, index: np.ndarray, generation: np.ndarray, priorities: np.ndarray) -> int:
        """update_if_present: set raw priorities (|delta| or delta^2) of slots whose generation still matches.

        Returns:
            How many priorities were applied.

        Raises:
            ValueError: on negative or non-finite priorities.
        """
        index = np.asarray(index, dtype=np.int64)
        priorities = np.asarray(priorities, dtype=np.float64)
        if len(priorities) and not (priorities.min() >= 0.0 and priorities.max() < np.inf):  # NaN fails too
            raise ValueError("priorities must be finite and >= 0")
        current = self.writer.is_current(index, np.asarray(generation, dtype=np.int64))
        if current.all():
            self.sampler.update(index, priorities)
            return len(index)
        self.sampler.update(index[current], priorities[current])
        return int(np.count_nonzero(current))

    # ------------------------------------------------------------------ accounting
    @property
    def nbytes(self) -> int:
        """Bytes allocated by storage, sampler and writer."""
        return self.storage.nbytes + self.sampler.nbytes + self.writer.nbytes

    @property
    def bytes_per_transition(self) -> float:
        """Allocated bytes / transition capacity."""
        return self.nbytes / self.capacity

    def stats(self) -> dict:
        """Counters for logs and metrics."""
        return {
            "size": len(self),
            "capacity": self.capacity,
            "inserted": self.inserted,
            "sampled": self.sampled,
            "gaps": self.gaps,
            "evicted": self.evicted,
            "bytes": self.nbytes,
        }
