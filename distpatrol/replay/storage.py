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
        self._state_fields = tuple((name, self.state_records[name]) for name in _STATE_FIELDS)
        self.outgoing = np.full((self.states, n_agents), -1, dtype=np.int32)
        """Slot of the transition that starts at each state for each agent (-1: none)."""
        self.transitions = np.zeros(capacity, dtype=TRANSITION)
        self.live = np.zeros(capacity, dtype=bool)
        self.size = 0
        """Live transitions."""

    # ------------------------------------------------------------------ states
    def write_states(self, state: StepState, rows: np.ndarray, start: int) -> None:
        """Copy the states of batch rows `rows` (ascending) into the ring slots from `start` on.

        The slots are claimed, and their old transitions invalidated, by `kernels.add_batch`.
        """
        n = len(rows)
        slots = slice(start, start + n) if start + n <= self.states else (start + np.arange(n)) % self.states
        every = n == len(state.active)
        for name, field in self._state_fields:
            values = getattr(state, name)
            field[slots] = values if every else values[rows]

    def gather_states(self, slots: np.ndarray) -> StepState:
        """The states in `slots`, stacked along a new first axis (field views of one gathered block)."""
        records = np.take(self.state_records, slots)  # np.take copies whole records, faster than fancy indexing
        return StepState(*(records[name] for name in _STATE_FIELDS))

    # ------------------------------------------------------------------ transitions
    def read(self, index: np.ndarray) -> tuple[np.ndarray, StepState, StepState]:
        """The transition records at `index` with their start and next states (one gather each)."""
        records = np.take(self.transitions, index)
        both = self.gather_states(records["ends"].T.ravel())  # all starts, then all next states
        return records, both.select(slice(0, len(index))), both.select(slice(len(index), None))

    @property
    def nbytes(self) -> int:
        """Bytes allocated by the state ring and the records."""
        arrays = (self.state_records, self.outgoing, self.transitions, self.live)
        return sum(a.nbytes for a in arrays) + self.state_writer.nbytes

    @property
    def bytes_per_transition(self) -> float:
        """Allocated bytes / transition capacity."""
        return self.nbytes / self.capacity
