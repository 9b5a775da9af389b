"""Greedy baseline (paper §5.4): each agent in turn takes the safe move of largest one-step gain."""

from __future__ import annotations

import numpy as np

from distpatrol.env.consensus import clear_of_claims


class GreedyPlanner:
    """One-step greedy fleet over all lakes; agent j sees the idleness already zeroed by agents 0..j-1.

    Gain of a move = sum over v in N(landing) of w(v) * (omega0 + omega_hat(v)), the reward of Eq. 8
    without redundancy. Agents choose in the fixed order 0..N-1 under the claims rule of safe
    consensus; ties go to the lowest action index; an agent with no safe move stays (-1).
    """

    name = "greedy"

    def reset(self, index: np.ndarray) -> None:
        """Greedy keeps no state between steps."""

    def act(self, env) -> np.ndarray:
        """(B, N) greedy safe actions, -1 where an agent must stay."""
        b, n = env.batch, env.n_agents
        lakes = np.arange(b)
        hood = env.neighbourhood
        flat_w = env.idleness.astype(np.float64).reshape(b, -1)  # a copy, zeroed as agents choose
        flat_omega = (env.cfg.omega0 + env.estimator.predict().astype(np.float64)).reshape(b, -1)
        pr, pc = env.positions[..., 0].astype(np.int64), env.positions[..., 1].astype(np.int64)
        start = np.moveaxis(env.positions, -1, 0).astype(np.float64)  # (2, B, N), as clear_of_claims takes cells
        claimed = start.copy()
        actions = np.full((b, n), -1, dtype=np.int64)
        for j in range(n):
            cand = env.moves.landing[pr[:, j], pc[:, j]].astype(np.int64)  # (B, 8, 2)
            ok = env.moves.complete[pr[:, j], pc[:, j]] & env.active[:, j, None]
            ok &= clear_of_claims(start, np.moveaxis(cand, -1, 0), claimed, np.full(b, j), env.cfg.d_safe, env.cfg.consensus_whole_move)
            cells, inside = _covered(cand, hood, env.width)  # (B, 8, K)
            gain = np.where(inside, flat_w[lakes[:, None, None], cells] * flat_omega[lakes[:, None, None], cells], 0.0)
            gain = np.where(ok, gain.sum(axis=2), -np.inf)
            pick = gain.argmax(axis=1)
            moves = ok[lakes, pick]
            actions[:, j] = np.where(moves, pick, -1)
            here = np.where(moves[:, None], cand[lakes, pick], env.positions[:, j])  # (B, 2): where agent j ends
            claimed[:, :, j] = here.T
            cells, inside = _covered(here[:, None], hood, env.width)
            seen = inside[:, 0] & env.active[:, j, None]
            rows = np.broadcast_to(lakes[:, None], seen.shape)
            flat_w[rows[seen], cells[:, 0][seen]] = 0.0
        return actions


def _covered(cells: np.ndarray, hood, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat (row * W + col) indices (B, A, K) of N(v) for cells (B, A, 2), and which of them belong to N(v)."""
    rows = cells[..., 0, None] + hood.offsets[:, 0]
    cols = cells[..., 1, None] + hood.offsets[:, 1]
    inside = hood.valid[cells[..., 0], cells[..., 1]]
    height = hood.valid.shape[0]
    return np.clip(rows, 0, height - 1) * width + np.clip(cols, 0, width - 1), inside
