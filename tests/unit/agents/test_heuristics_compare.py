"""Smoke comparison on the default map: final scores of every planner next to the random safe fleet."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.agents.heuristics import PLANNERS, make_planner
from distpatrol.agents.random_safe import RandomSafePolicy
from distpatrol.config.schema import EnvConfig
from distpatrol.launch.envs import make_vec_env


def _final_score(benchmark: str, name: str) -> np.ndarray:
    """(B,) score (lower is better) when every lake's episode ends."""
    env = make_vec_env(EnvConfig(batch=4, benchmark=benchmark))
    env.reset()
    if name == "random_safe":
        policy = RandomSafePolicy(env.batch, env.n_agents, seed=0)
    else:
        policy = make_planner(name, env, vrp_time_limit_s=0.5)
    score = np.zeros(env.batch)
    while env.active.any():
        out = env.step(policy.act(env))
        score = np.where(out.episode_done, out.metrics["score"], score)
    return score


@pytest.mark.parametrize("benchmark", ["shekel", "algae_bloom"])
def test_greedy_beats_random_on_the_default_map(benchmark):
    """Prints each method's mean final score; Greedy's is clearly below the random fleet's."""
    scores = {name: _final_score(benchmark, name) for name in ("random_safe",) + PLANNERS}
    for name, s in scores.items():
        print(f"{benchmark:12s} {name:12s} final score {s.mean():.3f}  per lake {np.round(s, 3).tolist()}")
    assert all(np.isfinite(s).all() and (s > 0).all() for s in scores.values())
    assert scores["greedy"].mean() < 0.75 * scores["random_safe"].mean()
