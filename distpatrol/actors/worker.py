"""EnvWorker: a VecPatrolEnv of B lakes acting with the shared Q-network and emitting StepBatches."""

from __future__ import annotations

import numpy as np

from distpatrol.agents.dqn.policy import QPolicy
from distpatrol.agents.dqn.schedules import epsilon_at
from distpatrol.agents.dqn.weights import load_weights_bytes
from distpatrol.config.schema import AgentConfig
from distpatrol.types import StepBatch, WeightsMsg


class EnvWorker:
    """Steps its lakes, anneals epsilon per episode, and packs what happened for the replay.

    Usage::

        first = worker.start()                 # StepBatch of every lake's initial state
        batches, finished = worker.step()      # StepBatches (transitions, then any new episodes) and episode stats
        worker.set_weights(msg)                # applied only when msg.version is newer
    """

    def __init__(self, *, worker_id: int, env, policy: QPolicy, agent: AgentConfig, total_episodes: int, n_workers: int = 1):
        self.worker_id = worker_id
        self.env = env
        self.policy = policy
        self.agent = agent
        self.total_episodes = total_episodes
        self.n_workers = n_workers
        self.seq = 0
        self.episodes_started = 0
        self.lake_epsilon = np.zeros(env.batch)

    @property
    def version(self) -> int:
        """Version of the weights in use."""
        return self.policy.version

    def start(self) -> StepBatch:
        """Reset every lake; the StepBatch of their initial states."""
        index = np.arange(self.env.batch)
        self.env.reset(index)
        self._begin_episodes(index)
        return self._first_batch(index)

    def step(self) -> tuple[list[StepBatch], list[dict]]:
        """One vectorized step; finished lakes start new episodes at once."""
        env = self.env
        was_active = env.active.copy()
        actions = self.policy.act(env)
        out = env.step(actions)
        batch = StepBatch(
            worker=self.worker_id, seq=self._next_seq(), version=self.version,
            lakes=np.arange(env.batch), first=np.zeros(env.batch, dtype=bool), state=env.state(),
            actions=actions.astype(np.int8), rewards=out.rewards, terminated=out.terminated,
            valid=was_active & (actions >= 0),
        )
        done = np.flatnonzero(out.episode_done)
        finished = [self._episode_stats(int(b), out.metrics) for b in done]
        batches = [batch]
        if len(done):
            env.reset(done)
            self.policy.reset(done)
            self._begin_episodes(done)
            batches.append(self._first_batch(done))
        return batches, finished

    def set_weights(self, msg: WeightsMsg) -> bool:
        """Load newer weights; returns whether they were applied."""
        if msg.version <= self.policy.version:
            return False
        load_weights_bytes(self.policy.net, msg.blob)
        self.policy.version = msg.version
        return True

    def counters(self) -> dict:
        """Schedule position, sequence number and RNG state, as JSON, for checkpoints."""
        return {
            "episodes_started": self.episodes_started,
            "lake_episodes": self.env.episodes.tolist(),
            "policy_rng": self.policy.rng.bit_generator.state,
            "worker_seq": self.seq,
        }

    def restore(self, counters: dict) -> None:
        """Continue the epsilon schedule and the episode seeds of a checkpointed run (call before `start`)."""
        self.episodes_started = int(counters["episodes_started"])
        self.env.episodes[:] = np.asarray(counters["lake_episodes"], dtype=self.env.episodes.dtype)
        self.policy.rng.bit_generator.state = counters["policy_rng"]

    def _begin_episodes(self, index: np.ndarray) -> None:
        for b in index:
            global_episode = self.episodes_started * self.n_workers + self.worker_id % self.n_workers
            self.lake_epsilon[b] = epsilon_at(self.agent, global_episode, self.total_episodes)
            self.episodes_started += 1
        self.policy.epsilon[index] = self.lake_epsilon[index]

    def _first_batch(self, index: np.ndarray) -> StepBatch:
        n = self.env.n_agents
        size = len(index)
        return StepBatch(
            worker=self.worker_id, seq=self._next_seq(), version=self.version, lakes=index,
            first=np.ones(size, dtype=bool), state=self.env.state().select(index),
            actions=np.full((size, n), -1, dtype=np.int8), rewards=np.zeros((size, n), dtype=np.float32),
            terminated=np.zeros((size, n), dtype=bool), valid=np.zeros((size, n), dtype=bool),
        )

    def _episode_stats(self, b: int, metrics: dict) -> dict:
        env = self.env
        return {
            "worker": self.worker_id,
            "lake": b,
            "seed": int(env.episode_seeds[b]),
            "epsilon": float(self.lake_epsilon[b]),
            "return": float(env.returns[b].mean()),
            **{k: float(metrics[k][b]) for k in ("score", "mean_idleness", "coverage", "r2", "steps")},
        }

    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq - 1
