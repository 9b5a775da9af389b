"""Safe consensus over whole moves: crossing boats are kept apart, the landing-only rule is the paper's."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from distpatrol.env.consensus import closest_separation2
from distpatrol.env.moves import DIRECTIONS
from distpatrol.testing.envs import make_env

SOUTH_EAST, EAST, SOUTH_WEST = 1, 2, 7  # actions (1, 1), (0, 1) and (1, -1)


def _crossing_env(open_lake, whole_move: bool):
    """Two boats two cells apart on one row, d_safe 1, moves of 2 cells: diagonals toward each other cross mid-move."""
    return make_env(
        open_lake, batch=1, n_agents=2, start_positions=((3, 3), (3, 5)), d_safe=1.0, movement_length=2,
        consensus_whole_move=whole_move,
    )


def _crossing_values() -> np.ndarray:
    """Agent 0 prefers south-east, agent 1 south-west: the boats would swap columns and meet at (4, 4).

    Agent 0 decides first; its path passes 1.41 cells from agent 1's cell, so it may go.
    """
    values = np.zeros((1, 2, 8))
    values[0, 0, SOUTH_EAST] = 2.0
    values[0, 1, SOUTH_WEST] = 1.0
    return values


def test_crossing_diagonals_are_refused_over_whole_moves(open_lake):
    env = _crossing_env(open_lake, whole_move=True)
    env.reset()
    actions = env.consensus(_crossing_values()).actions
    assert actions[0, 0] == SOUTH_EAST  # the more optimistic agent keeps its best move
    assert actions[0, 1] != SOUTH_WEST
    before = env.positions.copy()
    env.step(actions)
    gap = closest_separation2(before[0, 0] - before[0, 1], env.positions[0, 0] - env.positions[0, 1])
    assert gap >= 1.0 - 1e-9


def test_landing_only_rule_lets_them_cross(open_lake):
    """The paper's rule (configs/reference.yaml): the landings (5, 5) and (5, 3) are 2 cells apart, so both go."""
    env = _crossing_env(open_lake, whole_move=False)
    env.reset()
    actions = env.consensus(_crossing_values()).actions
    np.testing.assert_array_equal(actions, [[SOUTH_EAST, SOUTH_WEST]])


@pytest.mark.parametrize("whole_move", [True, False])
def test_a_boat_may_not_sweep_past_one_that_waits(open_lake, whole_move):
    """A move whose landing is clear but whose path passes within d_safe of a boat yet to decide is refused."""
    env = make_env(open_lake, batch=1, n_agents=2, start_positions=((3, 3), (4, 6)), d_safe=2.0, movement_length=6,
                   consensus_whole_move=whole_move)
    env.reset()
    values = np.zeros((1, 2, 8))
    values[0, 0, EAST] = 5.0  # along row 3: lands at (3, 9), 3.2 cells from (4, 6), passes 1 cell from it
    values[0, 1] = -1.0  # agent 1 decides second
    actions = env.consensus(values).actions
    assert (actions[0, 0] == EAST) == (not whole_move)


@settings(max_examples=200, deadline=None)
@given(
    begin=st.tuples(st.integers(-8, 8), st.integers(-8, 8)),
    moves=st.tuples(st.integers(0, 7), st.integers(0, 7), st.integers(0, 4), st.integers(0, 4)),
)
def test_closest_separation_matches_dense_sampling(begin, moves):
    """The closed form is the minimum over the step: never above a sampled instant, and reached by one."""
    a, b, la, lb = moves
    begin = np.array(begin, dtype=np.float64)
    end = begin + la * DIRECTIONS[a] - lb * DIRECTIONS[b]  # boat 1 moves la cells along a, boat 2 lb along b
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    sampled = (((begin + t * (end - begin)) ** 2).sum(axis=1)).min()
    exact = float(closest_separation2(begin, end))
    assert exact <= sampled + 1e-9
    assert sampled - exact <= 1e-4 * max(1.0, float(((end - begin) ** 2).sum()))
