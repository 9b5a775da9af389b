"""PettingZoo ParallelEnv of one lake: `lake_patrol_v0.parallel_env(**cfg)`.

This module is the ecosystem's entry point, so it composes an environment itself (through
distpatrol.launch.envs); the rest of distpatrol.env never imports above its layer.
"""

from __future__ import annotations

import functools
import json

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from distpatrol.env.moves import N_ACTIONS


def parallel_env(**cfg) -> LakePatrolEnv:
    """A lake_patrol_v0 ParallelEnv; keyword arguments are env config keys (n_agents=6, benchmark=...).

    `seed` seeds the episode stream; `benchmark_config` may carry a BenchmarkConfig; `render_mode="rgb_array"`
    makes `render()` return the lake as a picture.
    """
    from distpatrol.config.load import with_overrides
    from distpatrol.config.schema import BenchmarkConfig, EnvConfig
    from distpatrol.launch.envs import make_vec_env

    seed = int(cfg.pop("seed", 0))
    bench = cfg.pop("benchmark_config", None) or BenchmarkConfig()
    render_mode = cfg.pop("render_mode", None)
    overrides = [f"{key}={json.dumps(value)}" for key, value in cfg.items()] + ["batch=1"]
    env_cfg = with_overrides(EnvConfig(), overrides)
    return LakePatrolEnv(make_vec_env(env_cfg, bench, seed=seed), render_mode=render_mode)


class LakePatrolEnv(ParallelEnv):
    """One lake of a VecPatrolEnv (batch 1) with the PettingZoo parallel API.

    Agents are "asv_0" ... "asv_{N-1}"; an observation is {"observation": (C, H, W) uint8,
    "action_mask": (8,) int8 of the moves whose whole path stays in water}. Actions are applied as
    given (a blocked move stops at the shore); use `vec.consensus(values)` for safe joint actions.
    """

    metadata = {"name": "lake_patrol_v0", "render_modes": ["rgb_array"]}

    def __init__(self, vec, render_mode: str | None = None):
        if vec.batch != 1:
            raise ValueError(f"lake_patrol_v0 wraps one lake, got a batch of {vec.batch}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.vec = vec
        self.possible_agents = [f"asv_{i}" for i in range(vec.n_agents)]
        self.agents: list[str] = []
        self.render_mode = render_mode
        self._episode_seed: int | None = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Dict:
        """Observation planes and action mask."""
        shape = self.vec.observation_shape
        return spaces.Dict(
            {
                "observation": spaces.Box(0, 255, shape, dtype=np.uint8),
                "action_mask": spaces.Box(0, 1, (N_ACTIONS,), dtype=np.int8),
            }
        )

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Discrete:
        """The 8 headings."""
        return spaces.Discrete(N_ACTIONS)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; `seed` fixes it exactly."""
        seeds = None if seed is None else np.array([seed], dtype=np.uint64)
        obs = self.vec.reset(np.array([0]), seeds)
        self.agents = list(self.possible_agents)
        return self._observations(obs), {a: {} for a in self.agents}

    def step(self, actions: dict):
        """Apply the actions of the live agents."""
        joint = np.full((1, self.vec.n_agents), -1, dtype=np.int64)
        for agent, action in actions.items():
            joint[0, self.possible_agents.index(agent)] = int(action)
        out = self.vec.step(joint)
        live = list(self.agents)
        obs = self._observations(out.observations)
        rewards = {a: float(out.rewards[0, i]) for i, a in self._indexed(live)}
        terms = {a: bool(out.terminated[0, i]) for i, a in self._indexed(live)}
        truncs = {a: bool(out.truncated[0, i]) for i, a in self._indexed(live)}
        infos = {a: {k: float(v[0]) for k, v in out.metrics.items()} for a in live}
        self.agents = [a for i, a in self._indexed(live) if self.vec.active[0, i]]
        return {a: obs[a] for a in live}, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        """Global state: navigation, idleness and estimate planes, (3, H, W) uint8."""
        s = self.vec.state()
        return np.stack([self.vec.navigation, s.idleness[0], s.estimate[0]])

    def render(self) -> np.ndarray | None:
        """With render_mode "rgb_array", the lake as (H', W', 3) uint8: true and estimated importance and the fleet."""
        return self.vec.frame(0) if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Nothing to release."""

    def _indexed(self, agents: list[str]):
        return [(self.possible_agents.index(a), a) for a in agents]

    def _observations(self, planes: np.ndarray) -> dict:
        mask = self.vec.action_mask()[0].astype(np.int8)
        return {
            a: {"observation": planes[0, i], "action_mask": mask[i]}
            for i, a in enumerate(self.possible_agents)
            if a in self.agents
        }
