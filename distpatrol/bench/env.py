"""Environment throughput: agent-steps per second of a VecPatrolEnv driven by a random safe fleet."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from distpatrol.agents.random_safe import RandomSafePolicy
from distpatrol.config.schema import EnvConfig
from distpatrol.launch.envs import make_vec_env

#: The authors' grid, compared with when present (never copied into the project).
PAPER_GRID = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "ypacarai_57x60.txt"


def measure(env_cfg: EnvConfig, *, steps: int, seed: int = 0) -> dict:
    """Step env_cfg.batch lakes `steps` times (safe consensus and observations included)."""
    env = make_vec_env(env_cfg, seed=seed)
    policy = RandomSafePolicy(env.batch, env.n_agents, epsilon=0.3, seed=seed)
    env.reset()
    for _ in range(20):
        _advance(env, policy)
    agent_steps = 0
    consensus_s = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        c0 = time.perf_counter()
        actions = policy.act(env)
        consensus_s += time.perf_counter() - c0
        agent_steps += int(env.active.sum())
        _advance(env, policy, actions)
    elapsed = time.perf_counter() - t0
    return {
        "agent_steps_per_s": round(agent_steps / elapsed, 1),
        "env_steps_per_s": round(steps * env.batch / elapsed, 1),
        "step_ms": round(1000 * elapsed / steps, 4),
        "consensus_share": round(consensus_s / elapsed, 3),
        "batch": env.batch,
        "n_agents": env.n_agents,
        "estimator": env_cfg.estimator,
        "benchmark": env_cfg.benchmark,
        "map": env_cfg.map,
        "map_shape": list(env.mask.shape),
        "water_cells": int(env.mask.sum()),
        "steps": steps,
    }


def _advance(env, policy, actions=None) -> None:
    actions = policy.act(env) if actions is None else actions
    out = env.step(actions)
    done = np.flatnonzero(out.episode_done)
    if len(done):
        env.reset(done)
        policy.reset(done)


def bench_env(env_cfg: EnvConfig, *, steps: int = 1500, seed: int = 0) -> dict:
    """The default-map figure, plus the same run on the authors' grid when ../shared holds it."""
    result = {"bench": "env", "threads": _single_thread(), **measure(env_cfg, steps=steps, seed=seed)}
    if PAPER_GRID.exists():
        grid_cfg = dataclasses.replace(env_cfg, map=str(PAPER_GRID))
        result["paper_grid"] = measure(grid_cfg, steps=steps, seed=seed)
    else:
        result["paper_grid"] = f"skipped: {PAPER_GRID} not found"
    return result


def _single_thread() -> int:
    """Pin BLAS pools to one thread where threadpoolctl is available; the env itself is single-threaded."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return 1
    threadpool_limits(1)
    return 1
