"""Per-episode schedules: epsilon of the exploration and beta of the importance sampling."""

from __future__ import annotations

import math

from distpatrol.config.schema import AgentConfig, ReplayConfig


def epsilon_at(cfg: AgentConfig, episode: int, total_episodes: int) -> float:
    """Epsilon of training episode `episode` (0-based): decays from start to end over epsilon_fraction."""
    horizon = max(1.0, cfg.epsilon_fraction * total_episodes)
    p = min(1.0, episode / horizon)
    if cfg.epsilon_schedule == "linear":
        return cfg.epsilon_start + p * (cfg.epsilon_end - cfg.epsilon_start)
    if cfg.epsilon_start <= 0 or cfg.epsilon_end <= 0:
        return cfg.epsilon_end if p >= 1 else cfg.epsilon_start
    return math.exp(math.log(cfg.epsilon_start) + p * (math.log(cfg.epsilon_end) - math.log(cfg.epsilon_start)))


def beta_at(cfg: ReplayConfig, episode: int, total_episodes: int) -> float:
    """PER beta: linear from beta0 to beta_final over beta_fraction of training."""
    p = min(1.0, episode / max(1.0, cfg.beta_fraction * total_episodes))
    return cfg.beta0 + p * (cfg.beta_final - cfg.beta0)
