"""ReplayBuffer: storage, sampler, writer and rate limiter composed, with n-step returns over lake streams."""

from __future__ import annotations

import operator

import numpy as np

from distpatrol.config.schema import ReplayConfig
from distpatrol.replay import kernels
from distpatrol.replay.rate_limiter import RateLimiter
from distpatrol.replay.samplers import PrioritizedSampler, Sampler, UniformSampler
from distpatrol.replay.storage import Storage
from distpatrol.replay.writers import RoundRobinWriter
from distpatrol.types import ReplayStatus, Sample, SampleInfo, StepBatch

#: The streams of a worker not seen yet.
_NO_STREAMS = np.zeros(0, dtype=np.int64)


class NStepStreams:
    """Pending n-step transitions of every lake stream (worker, lake), as arrays (streams, N, n).

    Agent a's transition from state t collects r_{t+1} + gamma r_{t+2} + ... over k <= n steps and
    completes with next state t + k and discount gamma^k when k reaches n; with discount 0 when
    the agent terminates; and, bootstrapping from the stream's last state with gamma^k, when the
    agent has no transition in a batch (it stopped, e.g. truncated), when the stream starts a new
    episode, or when the stream breaks (a sequence gap or a restarted worker). With n = 1 nothing
    is ever pending. `kernels.add_batch` does this bookkeeping on `arrays`.
    """

    _GROWN = ("last_slot", "last_generation", "steps", "k", "slot", "generation", "action", "version", "reward")
    _get_grown = operator.attrgetter(*_GROWN)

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
        self.powers = self.gamma ** np.arange(n_step + 1)
        """gamma ** k for k = 0..n, computed by numpy once (the kernel looks them up)."""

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

    @property
    def arrays(self) -> tuple:
        """The `_GROWN` arrays, in order, as `kernels.add_batch` takes them."""
        return NStepStreams._get_grown(self)

    def worker_streams(self, worker: int) -> np.ndarray:
        """Stream ids of every lake seen from `worker`."""
        table = self.lake_streams.get(worker, np.zeros(0, dtype=np.int64))
        return table[table >= 0]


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
        for writeable in (True, False):  # load (or compile) add's kernel now, not in the first add
            self._store(-1, _no_lakes(n_agents, writeable), _NO_STREAMS)

    def __len__(self) -> int:
        """Live transitions held."""
        return self.storage.size

    # ------------------------------------------------------------------ writing
    def add(self, batch: StepBatch) -> int:
        """Store a worker's StepBatch and insert the agent-transitions it completes.

        Does not consult the rate limiter: workers gate their env steps on its headroom (ReplayService.credits).

        Returns:
            Agent-transitions inserted.
        """
        broken = self._check_seq(batch.worker, batch.seq)
        arrays = _batch_arrays(batch)
        result = self._store(batch.worker, arrays, broken)
        if result[0] == kernels.UNSEEN_LAKE:
            self.streams.ids(batch.worker, batch.lakes)
            result = self._store(batch.worker, arrays, broken)
        status, self.streams.pending, rows, orphans, slots, overflow, evicted = result
        storage, ring = self.storage, self.storage.state_writer
        if status == kernels.TOO_MANY_STATES:
            raise ValueError(f"{len(rows)} states in one batch exceed the state ring of {storage.states}")
        start, ring.cursor = ring.cursor % storage.states, ring.cursor + len(rows)  # the kernel claimed them
        self.writer.cursor += len(slots)
        storage.size += len(slots) - evicted - len(orphans)
        if len(orphans):  # live transitions that started at a recycled state: never sampled again
            self.sampler.remove(orphans)
        if len(slots):
            self.sampler.add(slots)
        self.limiter.insert(len(slots) + overflow)
        self.inserted += len(slots) + overflow
        self.evicted += len(orphans) + overflow + evicted
        storage.write_states(batch.state, rows, start)
        return len(slots)

    def _check_seq(self, worker: int, seq: int) -> np.ndarray:
        """Count missing sequence numbers; a gap or a restarted worker breaks its streams (returned, else none)."""
        expected = self.next_seq.get(worker, 0)
        self.next_seq[worker] = seq + 1
        if seq != expected:
            self.gaps += max(0, seq - expected)
            return self.streams.worker_streams(worker)
        return _NO_STREAMS

    def _store(self, worker: int, batch: tuple, broken: np.ndarray) -> tuple:
        """Run `kernels.add_batch` on `_batch_arrays` of a batch from `worker` and on the buffer's arrays."""
        streams, storage = self.streams, self.storage
        return kernels.add_batch(
            batch, streams.lake_streams.get(worker, _NO_STREAMS), broken, streams.arrays, streams.pending,
            streams.powers, storage.state_writer.generation, storage.state_writer.cursor, storage.outgoing,
            storage.transitions, storage.live, self.writer.generation, self.writer.cursor,
        )

    # ------------------------------------------------------------------ reading
    def sample(self, batch_size: int, beta: float) -> Sample | None:
        """A batch of transitions with IS weights for `beta`, or None while min_size or the ratio say wait."""
        if not self.can_sample(batch_size):
            return None
        index, weight = self.sampler.sample(batch_size, beta, self.rng)
        self.limiter.sample(batch_size)
        self.sampled += batch_size
        records, state, next_state = self.storage.read(index)
        return Sample(
            info=SampleInfo(
                index=index, generation=self.writer.generation[index], weight=weight, q=self.sampler.masses(index)
            ),
            state=state,
            next_state=next_state,
            agent=records["agent"],
            action=records["action"],
            reward=records["reward"],
            discount=records["discount"],
            version=records["version"],
        )

    def can_sample(self, batch_size: int) -> bool:
        """Whether `sample(batch_size, ...)` would give a batch now (a live transition, min_size and the ratio)."""
        return len(self) > 0 and self.limiter.can_sample(batch_size)

    def status(self, batch_size: int) -> ReplayStatus:
        """The priority mass, smallest mass and size a sharded learner splits its batches by, and whether a batch is ready."""
        size = len(self)
        mass, min_q = self.sampler.mass_range(size) if size else (0.0, float("inf"))
        return ReplayStatus(mass=mass, min_q=min_q, size=size, ready=self.can_sample(batch_size))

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


def _batch_arrays(batch: StepBatch) -> tuple:
    """The fields of `batch` that `kernels.add_batch` reads, in its order (rewards, terminated and actions
    C-contiguous, the layout it is compiled for)."""
    return (
        np.asarray(batch.lakes, dtype=np.int64), np.asarray(batch.first, dtype=bool),
        np.asarray(batch.valid, dtype=bool), batch.state.active, np.ascontiguousarray(batch.rewards),
        np.ascontiguousarray(batch.terminated), np.ascontiguousarray(batch.actions), batch.version,
    )


def _no_lakes(n_agents: int, writeable: bool) -> tuple:
    """`_batch_arrays` of a batch of no lakes, on which the add kernel changes nothing.

    The arrays have StepBatch's dtypes, writeable (batches built in process) or not (decoded from the wire).
    """
    flags = np.zeros((0, n_agents), dtype=bool)
    lakes, first = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    arrays = (lakes, first, flags, flags, flags.astype(np.float32), flags, flags.astype(np.int8))
    for array in arrays:
        array.flags.writeable = writeable
    return (*arrays, 0)
