"""Greedy: the choice of a brute-force enumeration of one-step gains, agent by agent over zeroed idleness."""

from __future__ import annotations

import numpy as np

from distpatrol.agents.heuristics import GreedyPlanner
from distpatrol.env.moves import N_ACTIONS
from distpatrol.testing.envs import make_env
from distpatrol.testing.oracles import naive_move, naive_neighbourhood


def _open_lake(h: int = 14, w: int = 16) -> np.ndarray:
    mask = np.zeros((h, w), dtype=bool)
    mask[1:-1, 1:-1] = True
    return mask


def _brute_force(env, b: int) -> list[int]:
    """Active agents 0..N-1 in turn: best landing >= d_safe from the claimed cells, over idleness zeroed so far."""
    cfg, mask = env.cfg, env.mask
    w = env.idleness[b].astype(np.float64).copy()
    omega = cfg.omega0 + env.estimator.predict()[b].astype(np.float64)
    claimed = [tuple(int(x) for x in p) for p in env.positions[b]]
    chosen = []
    for j in range(env.n_agents):
        best, best_gain = -1, -np.inf
        if not env.active[b, j]:
            chosen.append(best)
            continue
        for a in range(N_ACTIONS):
            landing, entered = naive_move(mask, claimed[j], a, cfg.movement_length)
            if len(entered) < cfg.movement_length:
                continue
            others = [c for k, c in enumerate(claimed) if k != j]
            if any(np.hypot(landing[0] - r, landing[1] - c) < cfg.d_safe - 1e-9 for r, c in others):
                continue
            gain = sum(w[v] * omega[v] for v in naive_neighbourhood(mask, landing, cfg.kappa, cfg.coverage))
            if gain > best_gain + 1e-9:
                best, best_gain = a, gain
        if best >= 0:
            claimed[j] = naive_move(mask, claimed[j], best, cfg.movement_length)[0]
        for v in naive_neighbourhood(mask, claimed[j], cfg.kappa, cfg.coverage):
            w[v] = 0.0
        chosen.append(best)
    return chosen


def test_greedy_matches_brute_force_over_an_episode():
    """On random idleness and along a real trajectory, every lake's actions equal the enumeration's."""
    env = make_env(_open_lake(), seed=4, batch=3, n_agents=3, d_safe=3.0, start_separation=3.0, max_distance=30.0)
    env.reset()
    rng = np.random.default_rng(0)
    env.idleness[:] = rng.random(env.idleness.shape).astype(np.float32) * env.mask
    policy = GreedyPlanner()
    while env.active.any():
        actions = policy.act(env)
        for b in range(env.batch):
            assert actions[b].tolist() == _brute_force(env, b)
        env.step(actions)


def test_second_agent_sees_the_first_ones_zeroed_idleness():
    """One hot cell within reach of both agents: agent 0 takes it, so agent 1 no longer heads for it."""
    mask = _open_lake()
    env = make_env(mask, batch=1, n_agents=2, d_safe=0.0, start_separation=0.0, start_positions=((7, 5), (7, 9)))
    env.reset()
    env.idleness[:] = 0.0
    env.idleness[0, 3, 5] = 1.0
    actions = GreedyPlanner().act(env)
    assert actions[0].tolist() == _brute_force(env, 0)
    first = tuple(int(x) for x in env.moves.landing[7, 5, actions[0, 0]])
    assert (3, 5) in naive_neighbourhood(mask, first, env.cfg.kappa, env.cfg.coverage)
    alone = make_env(mask, batch=1, n_agents=1, d_safe=0.0, start_positions=((7, 9),))
    alone.reset()
    alone.idleness[:] = env.idleness
    alone.estimator = env.estimator
    assert GreedyPlanner().act(alone)[0, 0] == 5  # by itself agent 1 heads north-west for the hot cell
    assert actions[0, 1] == 0  # after agent 0 every gain of agent 1 is zero: the lowest action


def test_ties_go_to_the_lowest_action_and_no_safe_move_stays():
    """With zero idleness every gain ties; an agent boxed in by land stays (-1)."""
    mask = _open_lake()
    mask[10, 10] = True
    env = make_env(mask, batch=1, n_agents=1, start_positions=((6, 6),), idleness_start=0.0)
    env.reset()
    assert GreedyPlanner().act(env)[0, 0] == 0
    boxed = np.zeros_like(mask)
    boxed[2:4, 2:4] = True
    env = make_env(boxed, batch=1, n_agents=1, start_positions=((2, 2),))
    env.reset()
    assert GreedyPlanner().act(env)[0, 0] == -1
