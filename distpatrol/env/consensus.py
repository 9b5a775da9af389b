"""Safe consensus (paper Algorithm 2): optimists first, every chosen move safe from land and agents."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distpatrol.env.moves import MoveTable


@dataclass(frozen=True)
class Consensus:
    """Actions chosen by safe consensus for B lakes of N agents."""

    actions: np.ndarray
    """(B, N) int64: the chosen action; -1 where the agent stays (no safe action, or inactive)."""
    stuck: np.ndarray
    """(B, N) bool: an active agent had no safe action and stays where it is."""


def safe_consensus(
    values: np.ndarray, positions: np.ndarray, active: np.ndarray, moves: MoveTable, d_safe: float
) -> Consensus:
    """Choose one safe action per active agent from per-action values (Q values or random draws).

    Agents decide in decreasing order of their best map-safe value. Each takes its best action
    whose whole path stays in water and whose landing cell is at least `d_safe` from every cell
    already claimed: the landings of the agents that decided before it and the current cells of
    the others (so staying is always safe when positions start d_safe apart). An agent left
    without a safe action stays and is reported as stuck.
    """
    b, n, _ = values.shape
    lakes = np.arange(b)
    pr, pc = positions[..., 0].astype(np.int64), positions[..., 1].astype(np.int64)
    map_safe = moves.complete[pr, pc] & active[..., None]  # (B, N, 8)
    landing = moves.landing[pr, pc].astype(np.int64)  # (B, N, 8, 2)
    masked = np.where(map_safe, values, -np.inf)
    best = masked.max(axis=2)
    order = np.argsort(-np.where(active, best, -np.inf), axis=1, kind="stable")
    claimed = positions.astype(np.int64).copy()  # (B, N, 2): current cells until each agent decides
    actions = np.full((b, n), -1, dtype=np.int64)
    for rank in range(n):
        j = order[:, rank]
        cand = landing[lakes, j]  # (B, 8, 2)
        ok = map_safe[lakes, j] & clear_of_claims(cand, claimed, j, d_safe)
        choice_values = np.where(ok, masked[lakes, j], -np.inf)
        pick = choice_values.argmax(axis=1)
        has_move = ok[lakes, pick]
        actions[lakes, j] = np.where(has_move, pick, -1)
        claimed[lakes, j] = np.where(has_move[:, None], cand[lakes, pick], claimed[lakes, j])
    stuck = active & (actions < 0)
    return Consensus(actions=actions, stuck=stuck)


def clear_of_claims(candidates: np.ndarray, claimed: np.ndarray, agent: np.ndarray, d_safe: float) -> np.ndarray:
    """(B, A) bool: candidate landings (B, A, 2) at least d_safe from every claimed cell (B, N, 2) but `agent`'s own (B,)."""
    diff = candidates[:, :, None, :].astype(np.int64) - claimed[:, None, :, :]  # (B, A, N, 2)
    dist2 = (diff**2).sum(axis=3).astype(np.float64)
    dist2[np.arange(len(candidates)), :, agent] = np.inf  # an agent never blocks itself
    return (dist2 >= d_safe * d_safe - 1e-9).all(axis=2)
