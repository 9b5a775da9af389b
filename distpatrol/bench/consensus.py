"""Safety along whole moves: how close pairs of boats pass during each step, and how often agents stay, per policy."""

from __future__ import annotations

import numpy as np

from distpatrol.config.schema import ExperimentConfig
from distpatrol.env.consensus import closest_separation2
from distpatrol.evaluation.policies import resolve_policy
from distpatrol.launch.envs import make_vec_env


def step_closest_distances(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(B, P) closest distance of every pair of agents over a step, each moving in a straight line from `before` to `after` (B, N, 2)."""
    i, j = np.triu_indices(before.shape[1], k=1)
    begin = np.moveaxis(before[:, i].astype(np.float64) - before[:, j], -1, 0)  # (2, B, P), as closest_separation2 takes them
    end = np.moveaxis(after[:, i].astype(np.float64) - after[:, j], -1, 0)
    return np.sqrt(closest_separation2(begin, end))


def measure_policy(cfg: ExperimentConfig, spec: str, *, steps: int) -> dict:
    """Drive env.batch lakes `steps` times with the policy `spec`, resetting finished lakes."""
    env = make_vec_env(cfg.env, seed=cfg.run.seed)
    policy = resolve_policy(spec, env, seed=cfg.run.seed, vrp_time_limit_s=cfg.evaluate.vrp_time_limit_s)
    env.reset()
    d_safe = cfg.env.d_safe
    pair_moves = below_d_safe = below_one = agent_steps = stays = 0
    closest = np.inf
    for _ in range(steps):
        was_active = env.active.copy()
        actions = np.where(was_active, np.asarray(policy.act(env)), -1)
        before = env.positions.copy()
        out = env.step(actions)
        dist = step_closest_distances(before, env.positions)
        pair_moves += dist.size
        below_d_safe += int((dist < d_safe - 1e-9).sum())
        below_one += int((dist < 1.0 - 1e-9).sum())
        closest = min(closest, float(dist.min(initial=np.inf)))
        agent_steps += int(was_active.sum())
        stays += int((was_active & (actions < 0)).sum())
        done = np.flatnonzero(out.episode_done)
        if len(done):
            env.reset(done)
            policy.reset(done)
    return {
        "pair_moves": pair_moves,
        "closer_than_d_safe": below_d_safe,
        "closer_than_1_cell": below_one,
        "closest_cells": round(closest, 4),
        "agent_steps": agent_steps,
        "stays_per_1000_agent_steps": round(1000 * stays / max(agent_steps, 1), 2),
    }


def bench_consensus(cfg: ExperimentConfig, specs: list[str], *, steps: int) -> dict:
    """measure_policy for every method spec under the config's consensus rule."""
    return {
        "bench": "consensus",
        "whole_move": cfg.env.consensus_whole_move,
        "d_safe": cfg.env.d_safe,
        "map": cfg.env.map,
        "batch": cfg.env.batch,
        "n_agents": cfg.env.n_agents,
        "steps": steps,
        "policies": {spec: measure_policy(cfg, spec, steps=steps) for spec in specs},
    }
