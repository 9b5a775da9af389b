"""Replay: compact storage of lake-step states, samplers, writers, rate limiting and the ReplayBuffer."""

from distpatrol.replay.buffer import ReplayBuffer
from distpatrol.replay.rate_limiter import RateLimiter, check_rate_limits
from distpatrol.replay.samplers import PrioritizedSampler, Sampler, UniformSampler
from distpatrol.replay.storage import Storage, state_slots
from distpatrol.replay.writers import RoundRobinWriter

__all__ = [
    "PrioritizedSampler",
    "RateLimiter",
    "ReplayBuffer",
    "RoundRobinWriter",
    "Sampler",
    "Storage",
    "UniformSampler",
    "check_rate_limits",
    "state_slots",
]
