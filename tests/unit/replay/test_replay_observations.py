"""Sampled states rebuild exactly the observations the environment built at those steps."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.agents.random_safe import RandomSafePolicy
from distpatrol.config.schema import ReplayConfig
from distpatrol.env.observations import build_agent_observations
from distpatrol.replay import ReplayBuffer
from distpatrol.testing.envs import make_env
from distpatrol.types import StepBatch, StepState


def _key(state: StepState, row: int) -> bytes:
    """The bytes of one lake's state: an exact identity for looking observations up."""
    return b"".join(np.ascontiguousarray(getattr(state, f)[row]).tobytes() for f in
                    ("idleness", "estimate", "positions", "active", "trail"))


def _first(env, index: np.ndarray, seq: int) -> StepBatch:
    n = env.n_agents
    shape = (len(index), n)
    return StepBatch(
        worker=0, seq=seq, version=0, lakes=index, first=np.ones(len(index), bool), state=env.state().select(index),
        actions=np.full(shape, -1, np.int8), rewards=np.zeros(shape, np.float32), terminated=np.zeros(shape, bool),
        valid=np.zeros(shape, bool),
    )


@pytest.mark.parametrize("layout", ["paper", "reference"])
@pytest.mark.parametrize("n_step", [1, 3])
def test_sampled_states_render_the_env_observations(layout, n_step):
    mask = np.zeros((14, 16), dtype=bool)
    mask[1:-1, 1:-1] = True
    env = make_env(mask, seed=4, batch=3, n_agents=3, max_distance=24.0, observation=layout, trail_length=4)
    policy = RandomSafePolicy(env.batch, env.n_agents, epsilon=0.5, seed=1)
    rb = ReplayBuffer(
        ReplayConfig(capacity=5000, min_size=1, n_step=n_step), n_agents=env.n_agents, height=env.height,
        width=env.width, trail_length=4, gamma=0.9,
    )
    seen: dict[bytes, np.ndarray] = {}

    def remember(state: StepState, lakes: np.ndarray) -> None:
        observations = env.observe()
        for row, lake in enumerate(lakes):
            seen[_key(state, row)] = observations[lake]

    env.reset()
    seq = 0
    batch = _first(env, np.arange(env.batch), seq)
    remember(batch.state, batch.lakes)
    rb.add(batch)
    for _ in range(60):
        was_active = env.active.copy()
        actions = policy.act(env)
        out = env.step(actions)
        seq += 1
        batch = StepBatch(
            worker=0, seq=seq, version=seq, lakes=np.arange(env.batch), first=np.zeros(env.batch, bool),
            state=env.state(), actions=actions.astype(np.int8), rewards=out.rewards, terminated=out.terminated,
            valid=was_active & (actions >= 0),
        )
        np.testing.assert_array_equal(out.observations, env.observe())
        remember(batch.state, batch.lakes)
        rb.add(batch)
        done = np.flatnonzero(out.episode_done)
        if len(done):
            env.reset(done)
            policy.reset(done)
            seq += 1
            batch = _first(env, done, seq)
            remember(batch.state, batch.lakes)
            rb.add(batch)
    assert len(rb) > 100
    sample = rb.sample(256, 0.4)
    for states in (sample.state, sample.next_state):
        rendered = build_agent_observations(states, sample.agent, env.navigation, layout)
        for i, agent in enumerate(sample.agent):
            np.testing.assert_array_equal(rendered[i], seen[_key(states, i)][agent])
