"""Compact replay storage: a ring of lake-step states and small agent-transition records that point into it."""

from __future__ import annotations

import numpy as np

from distpatrol.replay.writers import RoundRobinWriter
from distpatrol.types import StepState

#: Spare state slots, as a fraction of capacity / n_agents (see `state_slots`).
STATE_HEADROOM = 1 / 16

#: One agent-transition: its start and next state slots, n-step reward, discount, policy version,
#: agent and action (aligned, and int64 where Sample wants int64, so a gathered batch needs no casts).
TRANSITION = np.dtype(
    [
        ("version", np.int64),
        ("ends", np.int32, (2,)),
        ("reward", np.float32),
        ("discount", np.float32),
        ("agent", np.int64),
        ("action", np.int64),
    ],
    align=True,
)

_STATE_FIELDS = ("idleness", "estimate", "positions", "active", "trail")


def state_dtype(n_agents: int, height: int, width: int, trail_length: int) -> np.dtype:
    """The packed record of one lake-step state (the StepState fields of one lake): 2 H W + 5 N + 4 N T bytes.

    The int16 fields come right after the even-sized maps, so they stay 2-byte aligned.
    """
    return np.dtype(
        [
            ("idleness", np.uint8, (height, width)),
            ("estimate", np.uint8, (height, width)),
            ("positions", np.int16, (n_agents, 2)),
            ("trail", np.int16, (n_agents, trail_length, 2)),
            ("active", np.bool_, (n_agents,)),
        ]
    )


def state_slots(capacity: int, n_agents: int) -> int:
    """Size of the state ring for `capacity` agent-transitions of fleets of `n_agents`.

    A state starts at most one transition per agent, so capacity / n_agents states serve a full
    buffer when every agent of every stored state is active. The ring keeps 1/16 more, which covers
    the states that start no transition (episode ends, agents that stopped early, the n-step lag)
    while lakes average at least 16/17 of their fleet active. The ring is FIFO in arrival order and
    a transition's next state always arrives after its start state, so recycling the oldest state
    orphans only transitions that start there: those are invalidated, and with fewer active agents
    the buffer then holds fewer than `capacity` transitions instead of growing.

    Returns:
        ceil(capacity * (1 + STATE_HEADROOM) / n_agents), at least 2.
    """
    return max(2, int(np.ceil(capacity * (1 + STATE_HEADROOM) / n_agents)))


class Storage:
    """Where replay items live: each lake-step state once, each agent-transition as a 40-byte record.

    A state holds the uint8 idleness and estimate maps shared by all agents of its lake, the
    agents' positions, trails and activity: about 2 H W bytes. A transition record holds the slots
    of its start and next state, the agent, action, n-step reward, discount and policy version.

    Examples:
        >>> s = Storage(8, n_agents=2, height=3, width=4, trail_length=2)
        >>> s.states, s.capacity
        (5, 8)
    """

    def __init__(self, capacity: int, *, n_agents: int, height: int, width: int, trail_length: int):
        """Args:
        capacity: agent-transitions held.
        n_agents: fleet size N of every lake.
        height, width: map shape.
        trail_length: waypoints T per agent trail.
        """
        if not 1 <= n_agents <= 255:
            raise ValueError(f"n_agents must be in 1..255, got {n_agents}")
        self.capacity = capacity
        self.n_agents = n_agents
        self.states = state_slots(capacity, n_agents)
        self.state_writer = RoundRobinWriter(self.states)
        """Picks state slots; its generations tell whether a (slot, generation) reference still holds."""
        self.state_records = np.zeros(self.states, dtype=state_dtype(n_agents, height, width, trail_length))
        """One contiguous record per state, so a sampled state is one memory block."""
        self.outgoing = np.full((self.states, n_agents), -1, dtype=np.int32)
        """Slot of the transition that starts at each state for each agent (-1: none)."""
        self.transitions = np.zeros(capacity, dtype=TRANSITION)
        self.live = np.zeros(capacity, dtype=bool)
        self.size = 0
        """Live transitions."""

    # ------------------------------------------------------------------ states
    def write_states(self, state: StepState, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Store the states of batch rows `rows` in the next ring slots, recycling the oldest.

        Returns:
            (slots, generations, orphans): the slots and generations of the stored states, and the
            live transition slots that started at a recycled state (the caller invalidates them).
        """
        if len(rows) > self.states:
            raise ValueError(f"{len(rows)} states in one batch exceed the state ring of {self.states}")
        slots = self.state_writer.claim(len(rows))
        orphans = self._orphans(slots)
        self.outgoing[slots] = -1
        every = len(rows) == len(state.active)
        for name in _STATE_FIELDS:
            values = getattr(state, name)
            self.state_records[name][slots] = values if every else values[rows]
        return slots, self.state_writer.generation[slots], orphans

    def _orphans(self, slots: np.ndarray) -> np.ndarray:
        """Live transitions that start at state `slots` (about to be overwritten).

        An outgoing entry goes stale when its transition slot is rewritten; the start-slot check
        drops those, so each live transition is found once.
        """
        t = self.outgoing[slots]
        found = (t >= 0) & self.live[t] & (self.transitions["ends"][t, 0] == slots[:, None])
        return t[found].astype(np.int64)

    def states_alive(self, slots: np.ndarray, generations: np.ndarray) -> np.ndarray:
        """Which (state slot, generation) references still name the stored state."""
        return self.state_writer.is_current(slots, generations)

    def gather_states(self, slots: np.ndarray) -> StepState:
        """The states in `slots`, stacked along a new first axis (field views of one gathered block)."""
        records = np.take(self.state_records, slots)  # np.take copies whole records, faster than fancy indexing
        return StepState(*(records[name] for name in _STATE_FIELDS))

    # ------------------------------------------------------------------ transitions
    def write_transitions(
        self, slots: np.ndarray, *, state: np.ndarray, next_state: np.ndarray, agent: np.ndarray,
        action: np.ndarray, reward: np.ndarray, discount: np.ndarray, version: np.ndarray,
    ) -> int:
        """Write transition records into unique `slots`.

        Returns:
            How many of the slots held a live transition (now evicted).
        """
        evicted = int(np.count_nonzero(self.live[slots]))
        records = self.transitions
        records["ends"][slots, 0] = state
        records["ends"][slots, 1] = next_state
        for name, values in (("agent", agent), ("action", action), ("reward", reward), ("discount", discount),
                             ("version", version)):
            records[name][slots] = values
        self.live[slots] = True
        self.size += len(slots) - evicted
        self.outgoing[state, agent] = slots
        return evicted

    def read(self, index: np.ndarray) -> tuple[np.ndarray, StepState, StepState]:
        """The transition records at `index` with their start and next states (one gather each)."""
        records = np.take(self.transitions, index)
        both = self.gather_states(records["ends"].T.ravel())  # all starts, then all next states
        return records, both.select(slice(0, len(index))), both.select(slice(len(index), None))

    def invalidate(self, slots: np.ndarray) -> None:
        """Drop the live transitions in unique `slots`."""
        self.size -= int(np.count_nonzero(self.live[slots]))
        self.live[slots] = False

    @property
    def nbytes(self) -> int:
        """Bytes allocated by the state ring and the records."""
        arrays = (self.state_records, self.outgoing, self.transitions, self.live)
        return sum(a.nbytes for a in arrays) + self.state_writer.nbytes

    @property
    def bytes_per_transition(self) -> float:
        """Allocated bytes / transition capacity."""
        return self.nbytes / self.capacity
