"""Paired evaluation: every method patrols the same episodes (same ground truth, same starts)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from distpatrol.core import Policy
from distpatrol.env.metrics import METRICS, step_metrics
from distpatrol.env.patrolling import VecPatrolEnv


@dataclass(frozen=True)
class MethodLog:
    """Everything one method did over the paired episodes."""

    method: str
    """Label of the method."""
    seeds: np.ndarray
    """(E,) uint64 episode seeds: episode i used seed + i."""
    steps: dict[str, np.ndarray]
    """Metric -> (E, T_max) float64; column t holds the value after t steps (0 = at reset), NaN after the episode's end."""
    final: dict[str, np.ndarray]
    """Metric -> (E,) float64 value at the end of each episode."""
    agent_steps: int
    """Moves decided by the policy (active agents summed over steps)."""
    wall_s: float
    """Seconds spent building the policy, acting and stepping."""
    monitored: np.ndarray
    """(H, W) int64: how many times each cell was monitored, summed over agents, steps and episodes."""
    visited: np.ndarray
    """(K, 2) int16 (row, col) of every agent at reset and after each of its moves, over all episodes."""

    @property
    def episodes(self) -> int:
        """Number of episodes."""
        return len(self.seeds)


@dataclass
class _Batch:
    """What one batch env recorded for one method."""

    steps: dict[str, np.ndarray]
    final: dict[str, np.ndarray]
    agent_steps: int
    monitored: np.ndarray
    visited: list[np.ndarray]


def run_paired(
    make_env: Callable[[int], VecPatrolEnv],
    make_policy: Callable[[str, VecPatrolEnv], Policy],
    methods: Sequence[str],
    *,
    episodes: int,
    seed: int,
    batch: int = 16,
    progress: Callable[[str], None] | None = None,
) -> dict[str, MethodLog]:
    """Run `episodes` paired episodes of every method (episode i uses seed + i), min(batch, left) at a time."""
    # one env per distinct batch size B, shared by the methods; a method's policy is built once per env
    if episodes < 1 or batch < 1:
        raise ValueError(f"episodes and batch must be >= 1, got episodes={episodes}, batch={batch}")
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods must be distinct, got {list(methods)}")
    seeds = np.uint64(seed) + np.arange(episodes, dtype=np.uint64)
    chunks = [seeds[i : i + batch] for i in range(0, episodes, batch)]
    envs: dict[int, VecPatrolEnv] = {}
    logs = {}
    for method in methods:
        policies: dict[int, Policy] = {}
        parts: list[_Batch] = []
        wall = 0.0
        for chunk in chunks:
            b = len(chunk)
            if b not in envs:
                envs[b] = make_env(b)
                if envs[b].batch != b:
                    raise ValueError(f"make_env({b}) built an env of batch {envs[b].batch}")
            t0 = time.perf_counter()
            if b not in policies:
                policies[b] = make_policy(method, envs[b])
            parts.append(_run_batch(envs[b], policies[b], chunk))
            wall += time.perf_counter() - t0
            if progress is not None:
                progress(_progress_line(method, parts, episodes, wall))
        logs[method] = _merge(method, seeds, parts, wall)
    return logs


def _run_batch(env: VecPatrolEnv, policy: Policy, seeds: np.ndarray) -> _Batch:
    """Run one episode in each of the env's B lakes with the given seeds, until all have ended."""
    index = np.arange(env.batch)
    env.reset(index, seeds=seeds)
    policy.reset(index)
    width = env.max_steps + 1
    steps = {k: np.full((env.batch, width), np.nan) for k in METRICS}
    final = {k: np.full(env.batch, np.nan) for k in METRICS}
    for k, v in step_metrics(env).items():
        steps[k][:, 0] = v
    monitored = np.zeros(env.mask.shape, dtype=np.int64)
    visited = [env.positions.reshape(-1, 2).copy()]
    agent_steps = 0
    running = np.ones(env.batch, dtype=bool)
    t = 0
    while running.any():
        actions = policy.act(env)
        moving = env.active.copy()
        agent_steps += int(moving.sum())
        out = env.step(actions)
        t += 1
        for k, v in out.metrics.items():
            steps[k][running, t] = v[running]
        ended = out.episode_done & running
        for k, v in out.metrics.items():
            final[k][ended] = v[ended]
        monitored += env.redundancy.sum(axis=0)
        visited.append(env.positions[moving])
        running &= ~out.episode_done
    return _Batch(steps, final, agent_steps, monitored, visited)


def _merge(method: str, seeds: np.ndarray, parts: list[_Batch], wall: float) -> MethodLog:
    """Concatenate the batches of one method, padding the step axis with NaN."""
    width = max(p.steps["score"].shape[1] for p in parts)

    def pad(a: np.ndarray) -> np.ndarray:
        return np.pad(a, ((0, 0), (0, width - a.shape[1])), constant_values=np.nan)

    return MethodLog(
        method=method,
        seeds=seeds,
        steps={k: np.concatenate([pad(p.steps[k]) for p in parts]) for k in METRICS},
        final={k: np.concatenate([p.final[k] for p in parts]) for k in METRICS},
        agent_steps=sum(p.agent_steps for p in parts),
        wall_s=wall,
        monitored=sum(p.monitored for p in parts),
        visited=np.concatenate([v for p in parts for v in p.visited]).astype(np.int16),
    )


def _progress_line(method: str, parts: list[_Batch], episodes: int, wall: float) -> str:
    """One line: episodes done, running mean of the final score and R², throughput."""
    score = np.concatenate([p.final["score"] for p in parts])
    r2 = np.concatenate([p.final["r2"] for p in parts])
    agent_steps = sum(p.agent_steps for p in parts)
    return (
        f"{method} {len(score)}/{episodes} episodes  score {score.mean():.3f}  R2 {r2.mean():.3f}  "
        f"({agent_steps / max(wall, 1e-9):,.0f} agent-steps/s)"
    )
