"""NRPP, the random non-redundant planner (the authors' WanderingAgent): straight lines, random turns at the shore."""

from __future__ import annotations

import numpy as np

from distpatrol.agents.heuristics.preference import REVERSE, EpisodeWatch, act_safely, lake_rng
from distpatrol.env.moves import N_ACTIONS


class NRPPlanner:
    """Keep the heading while its move is safe; otherwise a uniform safe action, the reverse only as a last resort.

    Each lake draws from its own generator, seeded by the planner seed and the lake's episode seed
    at the episode's first step. Safety (water and d_safe) comes from safe consensus over values
    uniform in [0, 1), raised by 2 on the heading and lowered by 1 on its reverse.
    """

    name = "nrpp"

    def __init__(self, env, *, seed: int = 0):
        self.seed = seed
        self.heading = np.zeros((env.batch, env.n_agents), dtype=np.int64)
        """(B, N): the current heading of every agent."""
        self._rngs: list[np.random.Generator | None] = [None] * env.batch
        self._watch = EpisodeWatch()

    def reset(self, index: np.ndarray) -> None:
        """Draw new generators and headings for lakes `index` at their next step."""
        self._watch.forget(index)

    def act(self, env) -> np.ndarray:
        """(B, N) safe wandering actions, -1 where an agent must stay."""
        for b in self._watch.fresh(env):
            self._rngs[b] = lake_rng(self.seed, env.episode_seeds[b])
            self.heading[b] = self._rngs[b].integers(0, N_ACTIONS, size=env.n_agents)
        values = np.stack([rng.random((env.n_agents, N_ACTIONS)) for rng in self._rngs])
        np.put_along_axis(values, self.heading[..., None], 2.0, axis=2)
        np.put_along_axis(values, REVERSE[self.heading][..., None], -1.0, axis=2)
        actions = act_safely(env, values)
        self.heading = np.where(actions >= 0, actions, self.heading)
        return actions
