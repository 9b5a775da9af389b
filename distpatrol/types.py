"""Small value types that cross role boundaries: step states, transition batches, samples, weights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class StepState:
    """What a replay item needs to rebuild every agent's observation of B lakes at one step.

    Idleness and the importance estimate are quantised to uint8 (x 255) and shared by all the
    agents of a lake; positions and trails are small. About 2 * H * W bytes per lake and step.
    """

    idleness: np.ndarray
    """(B, H, W) uint8: idleness / w_max x 255."""
    estimate: np.ndarray
    """(B, H, W) uint8: estimated importance omega-hat x 255."""
    positions: np.ndarray
    """(B, N, 2) int16: agent cells (row, col)."""
    active: np.ndarray
    """(B, N) bool: the agent still has budget."""
    trail: np.ndarray
    """(B, N, T, 2) int16: the last T waypoints of each agent, newest last; -1 where none yet."""

    def select(self, index: np.ndarray) -> StepState:
        """The state of the lakes in `index` only."""
        return StepState(*(getattr(self, f)[index] for f in ("idleness", "estimate", "positions", "active", "trail")))

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays."""
        return sum(a.nbytes for a in (self.idleness, self.estimate, self.positions, self.active, self.trail))


@dataclass(frozen=True, eq=False)
class StepBatch:
    """What a worker emits after one vectorized step: the new state of L lake streams.

    A stream is one lake of one worker; its states arrive in order. Where `first` is set, the state
    starts an episode and carries no transitions; elsewhere the agent transitions go from the
    stream's previous state to `state`.
    """

    worker: int
    """Worker id."""
    seq: int
    """Sequence number of this batch from this worker, from 0 without gaps."""
    version: int
    """Version of the policy weights that chose the actions."""
    lakes: np.ndarray
    """(L,) int: lake index inside the worker, the stream id with `worker`."""
    first: np.ndarray
    """(L,) bool: the state starts an episode."""
    state: StepState
    """The state of the L lakes after the step (L in its batch axis)."""
    actions: np.ndarray
    """(L, N) int8 actions taken from the previous state (-1 = stayed)."""
    rewards: np.ndarray
    """(L, N) float32 rewards of those actions."""
    terminated: np.ndarray
    """(L, N) bool: the agent's episode ended (no bootstrap)."""
    valid: np.ndarray
    """(L, N) bool: the agent was active in the previous state, so the transition exists."""


@dataclass(frozen=True)
class SampleInfo:
    """Where sampled transitions live, so priorities can be written back safely."""

    index: np.ndarray
    """(S,) int64 slot of each transition."""
    generation: np.ndarray
    """(S,) int64 generation stamp of the slot when sampled; a later write bumps it."""
    weight: np.ndarray
    """(S,) float32 importance-sampling weight, normalised by the largest possible weight."""
    q: np.ndarray
    """(S,) float64 sampling mass of each transition when drawn ((p + eps)^alpha; 1 with uniform sampling)."""


@dataclass(frozen=True)
class ReplayStatus:
    """What a learner splits a batch across replay shards by: one shard's priority mass, smallest mass and size."""

    mass: float
    """Total sampling mass of the live transitions (their count with uniform sampling)."""
    min_q: float
    """Smallest sampling mass of a live transition (+inf when there is none)."""
    size: int
    """Live transitions held."""
    ready: bool
    """Whether the shard would serve a batch of the asked size now (min_size and the rate limiter)."""


@dataclass(frozen=True, eq=False)
class Sample:
    """A batch of S agent-transitions with the compact states to rebuild their observations."""

    info: SampleInfo
    """Slots, generations and IS weights."""
    state: StepState
    """(S, ...) the state each transition starts from (its batch axis is the sample axis)."""
    next_state: StepState
    """(S, ...) the state n steps later."""
    agent: np.ndarray
    """(S,) int64 agent index within its lake."""
    action: np.ndarray
    """(S,) int64 action."""
    reward: np.ndarray
    """(S,) float32 (n-step discounted) reward."""
    discount: np.ndarray
    """(S,) float32 gamma^k of the bootstrap, 0 where the agent terminated."""
    version: np.ndarray
    """(S,) int64 policy version that produced the transition."""


@dataclass(frozen=True)
class WeightsMsg:
    """Versioned network weights: receivers apply only versions newer than theirs."""

    version: int
    """Monotonic version, one per publish."""
    blob: bytes
    """safetensors bytes of the state dict."""
