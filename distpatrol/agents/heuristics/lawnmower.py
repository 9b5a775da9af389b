"""Lawnmower baseline: a boustrophedon sweep per agent, each agent with its own heading."""

from __future__ import annotations

import numpy as np

from distpatrol.agents.heuristics.preference import REVERSE, EpisodeWatch, act_safely, closeness
from distpatrol.env.moves import N_ACTIONS


class LawnmowerPlanner:
    """Go straight while the move is complete; when the shore blocks, shift sideways one lane and reverse.

    Agent i sweeps along heading 2i (then the diagonals for i >= 4) and shifts towards the heading
    90 degrees on; a lane is floor((2 kappa + 1) / d_move) moves wide (at least one). A blocked
    shift turns the shift direction around. Moves go through safe consensus, which falls back to
    the action closest in angle when another agent is in the way.
    """

    name = "lawnmower"

    def __init__(self, env):
        b, n = env.batch, env.n_agents
        self.lane_moves = max(1, int((2 * env.cfg.kappa + 1) // env.cfg.movement_length))
        agents = np.arange(n)
        self._first_sweep = (2 * agents + agents // (N_ACTIONS // 2)) % N_ACTIONS
        self.sweep = np.zeros((b, n), dtype=np.int64)
        """(B, N): heading of the current sweep."""
        self.shift = np.zeros((b, n), dtype=np.int64)
        """(B, N): heading of the sideways shifts."""
        self.shifting = np.zeros((b, n), dtype=np.int64)
        """(B, N): shift moves left before the next sweep (0 while sweeping)."""
        self._watch = EpisodeWatch()

    def reset(self, index: np.ndarray) -> None:
        """Restart the sweeps of lakes `index` at their next step."""
        self._watch.forget(index)

    def act(self, env) -> np.ndarray:
        """(B, N) safe sweep actions, -1 where an agent must stay."""
        fresh = self._watch.fresh(env)
        self.sweep[fresh] = self._first_sweep
        self.shift[fresh] = (self._first_sweep + 2) % N_ACTIONS
        self.shifting[fresh] = 0
        complete = env.action_mask()
        turn = (self.shifting == 0) & ~_allowed(complete, self.sweep) & env.active
        self.shifting = np.where(turn, self.lane_moves, self.shifting)
        self.sweep = np.where(turn, REVERSE[self.sweep], self.sweep)
        shifting = self.shifting > 0
        self.shift = np.where(shifting & ~_allowed(complete, self.shift), REVERSE[self.shift], self.shift)
        actions = act_safely(env, closeness(np.where(shifting, self.shift, self.sweep)))
        self.shifting = np.where(shifting & (actions >= 0), self.shifting - 1, self.shifting)
        return actions


def _allowed(complete: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """(B, N) bool: the move along `heading` (B, N) is complete."""
    return np.take_along_axis(complete, heading[..., None], axis=2)[..., 0]
