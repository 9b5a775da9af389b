"""The lake_patrol_v0 PettingZoo ParallelEnv."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo import ParallelEnv
from pettingzoo.test import parallel_api_test

from distpatrol.env import lake_patrol_v0


def small_env(**kw):
    return lake_patrol_v0.parallel_env(map="random:3:20x20", max_distance=24.0, start_separation=2.0, **kw)


def test_passes_the_parallel_api_test():
    env = small_env(n_agents=3)
    assert isinstance(env, ParallelEnv)
    parallel_api_test(env, num_cycles=40)


def test_agents_observations_and_masks():
    env = small_env(n_agents=4)
    obs, infos = env.reset(seed=7)
    assert env.agents == ["asv_0", "asv_1", "asv_2", "asv_3"] and set(infos) == set(env.agents)
    first = obs["asv_0"]
    assert first["observation"].shape == env.observation_space("asv_0")["observation"].shape
    assert first["observation"].dtype == np.uint8 and first["action_mask"].dtype == np.int8
    assert env.observation_space("asv_1") is env.observation_space("asv_1")


def test_agents_leave_when_their_budget_is_spent():
    env = small_env(n_agents=2, seed=1)
    obs, _ = env.reset(seed=3)
    steps = 0
    while env.agents:
        actions = {a: int(np.flatnonzero(obs[a]["action_mask"])[0]) if obs[a]["action_mask"].any() else 0 for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        assert all(r >= 0 for r in rewards.values())
        steps += 1
        assert steps < 100
    assert steps >= 12  # 24 cells of budget at <= 2.83 cells per move


def test_same_seed_same_episode():
    a, b = small_env(n_agents=2), small_env(n_agents=2)
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    for agent in oa:
        np.testing.assert_array_equal(oa[agent]["observation"], ob[agent]["observation"])


def test_bad_config_key_is_rejected():
    from distpatrol.config.errors import ConfigError

    with pytest.raises(ConfigError, match="n_agent"):
        lake_patrol_v0.parallel_env(n_agent=3)


def test_rgb_array_render_shows_both_fields_and_the_fleet():
    env = lake_patrol_v0.parallel_env(n_agents=3, benchmark="algae_bloom", render_mode="rgb_array")
    env.reset(seed=1)
    first = env.render()
    h, w = env.vec.mask.shape
    assert first.dtype == np.uint8 and first.shape == (4 * h, 4 * (2 * w + 1), 3)
    env.step({a: 2 for a in env.agents})  # everyone east: the trails grow, the picture changes
    assert not np.array_equal(first, env.render())
    assert lake_patrol_v0.parallel_env(n_agents=2).render() is None
    with pytest.raises(ValueError, match="render_mode must be one of"):
        lake_patrol_v0.parallel_env(n_agents=2, render_mode="human")
