"""Lawnmower: boustrophedon lanes cover an open rectangular lake within the budget."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.agents.heuristics import LawnmowerPlanner
from distpatrol.testing.envs import make_env


def _open_lake(h: int, w: int) -> np.ndarray:
    mask = np.zeros((h, w), dtype=bool)
    mask[1:-1, 1:-1] = True
    return mask


def _coverage(env, planner) -> float:
    """Play the episode out; the fraction of water monitored at least once."""
    while env.active.any():
        out = env.step(planner.act(env))
    return float(out.metrics["coverage"].min())


@pytest.mark.parametrize("movement_length", [1, 2, 3])
def test_one_agent_covers_a_rectangle(movement_length):
    """A lone sweeper monitors > 90 % of a 24 x 30 lake with a budget near the lane length times the lanes."""
    env = make_env(_open_lake(24, 30), seed=1, batch=4, n_agents=1, movement_length=movement_length, max_distance=260.0)
    env.reset()
    assert _coverage(env, LawnmowerPlanner(env)) > 0.9


def test_fleet_spreads_and_covers_a_rectangle():
    """Four agents with different headings cover a 30 x 40 lake with 150 cells each (the paper gives 400)."""
    env = make_env(_open_lake(30, 40), seed=2, batch=3, n_agents=4, max_distance=150.0)
    env.reset()
    planner = LawnmowerPlanner(env)
    first = planner.act(env)
    assert len({int(a) for a in first[0]}) > 1
    env.step(first)
    assert _coverage(env, planner) > 0.9


def test_sweeps_straight_then_shifts_one_lane():
    """Agent 0 from the north shore: south to the south shore, one lane (2 moves of 2 cells) east, then north."""
    env = make_env(_open_lake(20, 20), batch=1, n_agents=1, start_positions=((1, 3),), max_distance=60.0)
    env.reset()
    planner = LawnmowerPlanner(env)
    actions = []
    for _ in range(14):
        a = planner.act(env)
        actions.append(int(a[0, 0]))
        env.step(a)
    assert actions == [0] * 8 + [2, 2] + [4] * 4
