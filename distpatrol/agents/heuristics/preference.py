"""Shared by the planners: preferred actions turned into safe moves, and new-episode tracking."""

from __future__ import annotations

import numpy as np

from distpatrol.env.consensus import safe_consensus
from distpatrol.env.moves import N_ACTIONS

#: The opposite of every action (heading k + 180 degrees).
REVERSE = (np.arange(N_ACTIONS) + N_ACTIONS // 2) % N_ACTIONS


def closeness(preferred: np.ndarray) -> np.ndarray:
    """(..., 8) consensus values: 4 minus each action's angular distance (in 45-degree steps) to `preferred` (...)."""
    gap = np.abs(np.arange(N_ACTIONS) - np.asarray(preferred)[..., None]) % N_ACTIONS
    return (N_ACTIONS // 2 - np.minimum(gap, N_ACTIONS - gap)).astype(np.float64)


def act_safely(env, values: np.ndarray, stay: np.ndarray | None = None) -> np.ndarray:
    """(B, N) actions of safe consensus over `values`; agents in `stay` (B, N) stay and keep their cells claimed."""
    active = env.active if stay is None else env.active & ~stay
    return safe_consensus(values, env.positions, active, env.moves, env.cfg.d_safe, env.cfg.consensus_whole_move).actions


class EpisodeWatch:
    """Tells a planner which lakes began an episode since it last looked (via reset or the env's episode counter)."""

    def __init__(self) -> None:
        self._seen: np.ndarray | None = None

    def forget(self, index: np.ndarray) -> None:
        """Treat lakes `index` as new at the next look."""
        if self._seen is not None:
            self._seen[np.asarray(index, dtype=np.int64)] = -1

    def fresh(self, env) -> np.ndarray:
        """Indices of the lakes whose episode is new to the planner; they count as seen afterwards."""
        if self._seen is None:
            self._seen = np.full(env.batch, -1, dtype=np.int64)
        new = np.flatnonzero(self._seen != env.episodes)
        self._seen[new] = env.episodes[new]
        return new


def lake_rng(seed: int, episode_seed) -> np.random.Generator:
    """The generator of one lake's episode: fixed by the planner seed and the episode seed."""
    return np.random.default_rng([int(seed), int(episode_seed)])
