"""A random safe fleet: each agent keeps its heading or draws a random safe one, then safe consensus."""

from __future__ import annotations

import numpy as np

from distpatrol.env.moves import N_ACTIONS


class RandomSafePolicy:
    """Random walk through safe consensus; with probability 1 - epsilon an agent prefers its last heading."""

    name = "random_safe"

    def __init__(self, batch: int, n_agents: int, *, epsilon: float = 1.0, seed: int = 0):
        self.epsilon = epsilon
        self.rng = np.random.default_rng(seed)
        self.heading = self.rng.integers(0, N_ACTIONS, size=(batch, n_agents))

    def reset(self, index: np.ndarray) -> None:
        """Forget the headings of lakes `index`."""
        self.heading[index] = self.rng.integers(0, N_ACTIONS, size=self.heading[index].shape)

    def act(self, env) -> np.ndarray:
        """(B, N) safe actions, -1 where an agent must stay."""
        values = self.rng.random((env.batch, env.n_agents, N_ACTIONS))
        keep = self.rng.random((env.batch, env.n_agents)) >= self.epsilon
        b, n = np.nonzero(keep)
        values[b, n, self.heading[b, n]] += 1.0
        chosen = env.consensus(values).actions
        self.heading = np.where(chosen >= 0, chosen, self.heading)
        return chosen
