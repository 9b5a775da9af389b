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
    values: np.ndarray, positions: np.ndarray, active: np.ndarray, moves: MoveTable, d_safe: float,
    whole_move: bool,
) -> Consensus:
    """Choose one safe action per active agent from per-action values (Q values or random draws).

    Agents decide in decreasing order of their best map-safe value. Each takes its best action
    whose whole path stays in water and that keeps `d_safe` from every claim: the moves of the
    agents that decided before it and the current cells of the others (so staying is always safe
    when positions start d_safe apart). With `whole_move` the distance is kept at every instant
    of the step (see `clear_of_claims`), otherwise at the landing cells only (the paper's rule).
    An agent left without a safe action stays and is reported as stuck.
    """
    b, n, _ = values.shape
    lakes = np.arange(b)
    pr, pc = positions[..., 0].astype(np.int64), positions[..., 1].astype(np.int64)
    map_safe = moves.complete[pr, pc] & active[..., None]  # (B, N, 8)
    landing = np.moveaxis(moves.landing[pr, pc], -1, 0).astype(np.float64)  # (2, B, N, 8): rows, cols
    masked = np.where(map_safe, values, -np.inf)
    best = masked.max(axis=2)
    order = np.argsort(-np.where(active, best, -np.inf), axis=1, kind="stable")
    start = np.moveaxis(positions, -1, 0).astype(np.float64)  # (2, B, N)
    claimed = start.copy()  # where each agent ends the step: its current cell until it decides
    actions = np.full((b, n), -1, dtype=np.int64)
    for rank in range(n):
        j = order[:, rank]
        cand = landing[:, lakes, j]  # (2, B, 8)
        ok = map_safe[lakes, j] & clear_of_claims(start, cand, claimed, j, d_safe, whole_move)
        choice_values = np.where(ok, masked[lakes, j], -np.inf)
        pick = choice_values.argmax(axis=1)
        has_move = ok[lakes, pick]
        actions[lakes, j] = np.where(has_move, pick, -1)
        claimed[:, lakes, j] = np.where(has_move, cand[:, lakes, pick], claimed[:, lakes, j])
    stuck = active & (actions < 0)
    return Consensus(actions=actions, stuck=stuck)


def clear_of_claims(
    start: np.ndarray, candidates: np.ndarray, claimed: np.ndarray, agent: np.ndarray, d_safe: float, whole_move: bool
) -> np.ndarray:
    """(B, A) bool: `agent`'s (B,) candidate moves keep d_safe from every other agent's claimed move.

    Cells are float64 with the (row, col) axis first. Every agent moves in a straight line from
    its cell in `start` (2, B, N) to its cell in `claimed` (2, B, N), the agent itself to each of
    its candidate landings (2, B, A), all over the same step at constant speed. With `whole_move`
    the separation of two agents, linear in time, is checked at its closest instant in the step;
    otherwise at the end of the step only.
    """
    lakes = np.arange(start.shape[1])
    end = candidates[:, :, :, None] - claimed[:, :, None, :]  # (2, B, A, N): separation at the end of the step
    if whole_move:
        begin = (start[:, lakes, agent][:, :, None] - start)[:, :, None, :]  # (2, B, 1, N): at its start
        dist2 = closest_separation2(begin, end)
    else:
        dist2 = end[0] * end[0] + end[1] * end[1]
    dist2[lakes, :, agent] = np.inf  # an agent never blocks itself
    return dist2.min(axis=2) >= d_safe * d_safe - 1e-9


def closest_separation2(begin: np.ndarray, end: np.ndarray) -> np.ndarray:
    """(...) float64: smallest squared length of a separation moving linearly from `begin` to `end` (2, ...) over a step.

    |b + t v|^2 with v = end - begin is a parabola in t, smallest at t = -b.v / |v|^2, clipped to
    the step [0, 1] (t = 0 when v = 0). `begin` broadcasts against `end`.
    """
    v = end - begin
    speed2 = v[0] * v[0] + v[1] * v[1]
    toward = -(begin[0] * v[0] + begin[1] * v[1])
    t = np.minimum(np.maximum(toward, 0.0) / np.maximum(speed2, 1e-12), 1.0)
    gap = begin + t * v
    return gap[0] * gap[0] + gap[1] * gap[1]
