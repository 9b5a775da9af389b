"""VRP: tours cover the move lattice, are closed, respect the time limit, and agents follow them."""

from __future__ import annotations

import time

import numpy as np
import pytest

from distpatrol.agents.heuristics import VRPPlanner
from distpatrol.agents.heuristics.vrp import build_lattice, solve_tours
from distpatrol.testing.envs import make_env


def _open_lake(h: int, w: int) -> np.ndarray:
    mask = np.zeros((h, w), dtype=bool)
    mask[1:-1, 1:-1] = True
    return mask


def _lattice_cells(mask: np.ndarray, cell, spacing: int) -> set:
    """Water cells with row = cell row and col = cell col modulo the spacing."""
    rows, cols = np.nonzero(mask)
    keep = (rows % spacing == cell[0] % spacing) & (cols % spacing == cell[1] % spacing)
    return set(zip(rows[keep].tolist(), cols[keep].tolist()))


@pytest.mark.parametrize(
    "starts", [((3, 3),), ((3, 3), (9, 11)), ((1, 1), (5, 5), (9, 9), (1, 11), (9, 1), (5, 13))]
)
def test_tours_are_closed_and_visit_every_lattice_node(starts):
    """One closed tour per agent from its start; together they visit every node of the start lattice."""
    mask = _open_lake(12, 16)
    env = make_env(mask, batch=2, n_agents=len(starts), start_positions=starts)
    env.reset()
    planner = VRPPlanner(env, time_limit_s=0.1)
    planner.act(env)
    for b in range(env.batch):
        tours = planner.tour_cells(b)
        assert len(tours) == len(starts)
        for tour, start in zip(tours, starts):
            assert tuple(tour[0]) == tuple(tour[-1]) == start
        visited = {tuple(c) for tour in tours for c in tour.tolist()}
        assert visited == _lattice_cells(mask, starts[0], env.cfg.movement_length)


def test_solver_respects_the_time_limit():
    """About 240 nodes solve within the limit plus a small margin."""
    mask = _open_lake(32, 32)
    env = make_env(mask, batch=1, n_agents=4)
    lattice = build_lattice(env.moves, mask, (1, 1), 2)
    depots = lattice.node_of[[1, 1, 29, 29], [1, 29, 1, 29]]
    t0 = time.perf_counter()
    tours = solve_tours(lattice.dist, depots, 0.3)
    assert time.perf_counter() - t0 < 0.3 + 1.0
    assert sorted(np.concatenate([t[1:-1] for t in tours]).tolist() + list(depots)) == list(range(len(lattice.cells)))


def test_a_search_that_finds_nothing_in_time_keeps_the_tours_it_started_from():
    """With 1 ns to search, OR-Tools returns no solution of its own: the starting tours still cover the lattice."""
    mask = _open_lake(32, 32)
    env = make_env(mask, batch=1, n_agents=4)
    lattice = build_lattice(env.moves, mask, (1, 1), 2)
    depots = lattice.node_of[[1, 1, 29, 29], [1, 29, 1, 29]]
    tours = solve_tours(lattice.dist, depots, 1e-9)
    assert [t[0] for t in tours] == [t[-1] for t in tours] == depots.tolist()
    assert sorted(np.concatenate([t[1:-1] for t in tours]).tolist() + list(depots)) == list(range(len(lattice.cells)))


def test_agent_follows_its_route_in_order():
    """On an open lake a lone agent reaches its tour nodes in tour order, lap after lap."""
    env = make_env(_open_lake(10, 12), batch=1, n_agents=1, start_positions=((3, 3),), max_distance=200.0)
    env.reset()
    planner = VRPPlanner(env, time_limit_s=0.1)
    path = [tuple(env.positions[0, 0])]
    while env.active.any():
        env.step(planner.act(env))
        path.append(tuple(int(x) for x in env.positions[0, 0]))
    tour = planner.tour_cells(0)[0]
    gap = np.abs(np.diff(tour, axis=0))
    length = (gap.max(axis=1) + (np.sqrt(2.0) - 1.0) * gap.min(axis=1)).sum()  # open water: octile distances
    cycle = [tuple(c) for c in tour[:-1].tolist()]
    laps = int(env.cfg.max_distance // length)
    wanted = iter(cycle * laps)
    target = next(wanted)
    for cell in path:
        if cell == target:
            target = next(wanted, None)
    assert target is None, "the agent skipped a tour node"
    assert laps >= 2


def test_fixed_starts_solve_once():
    """A second episode from the same starts reuses the tours without calling the solver."""
    env = make_env(_open_lake(12, 16), batch=1, n_agents=2, start_positions=((3, 3), (9, 11)))
    env.reset()
    planner = VRPPlanner(env, time_limit_s=0.5)
    t0 = time.perf_counter()
    planner.act(env)
    first = time.perf_counter() - t0
    before = planner.tour_cells(0)
    env.reset()
    planner.reset(np.array([0]))
    t0 = time.perf_counter()
    planner.act(env)
    assert first >= 0.45 and time.perf_counter() - t0 < 0.2
    assert all((a == b).all() for a, b in zip(before, planner.tour_cells(0)))


def test_start_off_the_lattice_is_a_clear_error():
    """A start on another lattice class, or cut off from agent 0's, names the agent and the cells."""
    env = make_env(_open_lake(12, 16), batch=1, n_agents=2, start_positions=((3, 3), (3, 8)))
    env.reset()
    with pytest.raises(ValueError, match=r"agent 1 starts at cell \(3, 8\), off the lattice of agent 0's start \(3, 3\)"):
        VRPPlanner(env).act(env)
    split = _open_lake(12, 16)
    split[:, 7] = False
    env = make_env(split, batch=1, n_agents=2, start_positions=((3, 3), (3, 11)))
    env.reset()
    with pytest.raises(ValueError, match=r"agent 1 starts at cell \(3, 11\), not reachable by whole moves"):
        VRPPlanner(env).act(env)
