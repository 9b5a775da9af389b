"""NRPP: straight lines until the shore, random non-reversing turns, repeatable under its seed."""

from __future__ import annotations

import numpy as np

from distpatrol.agents.heuristics import NRPPlanner
from distpatrol.agents.heuristics.preference import REVERSE
from distpatrol.maps import random_lake
from distpatrol.testing.envs import make_env


def test_keeps_straight_until_the_shore_and_never_reverses_needlessly():
    """A lone wanderer changes heading only when its move is incomplete, and reverses only when nothing else is."""
    lake = random_lake(11, (28, 28), n_islands=2)
    env = make_env(lake.mask, seed=3, batch=4, n_agents=1, max_distance=150.0)
    env.reset()
    planner = NRPPlanner(env, seed=1)
    previous, turns = None, 0
    while env.active.any():
        complete = env.action_mask()
        actions = planner.act(env)
        for b in np.flatnonzero(env.active[:, 0]):
            a = int(actions[b, 0])
            if previous is not None and a != previous[b]:
                turns += 1
                assert not complete[b, 0, previous[b]], "turned while the heading was open"
                others = complete[b, 0].copy()
                others[REVERSE[previous[b]]] = False
                assert a != REVERSE[previous[b]] or not others.any(), "reversed with another way open"
        previous = actions[:, 0].copy()
        env.step(actions)
    assert turns > 4


def test_same_seeds_repeat_and_another_seed_differs():
    """The actions depend only on the planner seed and the env's episode seeds."""

    def run(seed):
        env = make_env(random_lake(5, (24, 24)).mask, seed=9, batch=2, n_agents=3, max_distance=60.0)
        env.reset()
        planner, taken = NRPPlanner(env, seed=seed), []
        while env.active.any():
            taken.append(planner.act(env))
            env.step(taken[-1])
        return np.concatenate(taken)

    assert (run(1) == run(1)).all()
    assert not np.array_equal(run(1), run(2))
