"""Small environments on a given water mask, for tests."""

from __future__ import annotations

import dataclasses

import numpy as np

from distpatrol.benchmarks import make_ground_truth
from distpatrol.config.schema import EnvConfig
from distpatrol.env.patrolling import VecPatrolEnv
from distpatrol.maps import Lake
from distpatrol.models.myopic import MyopicEstimator


def make_env(mask: np.ndarray, seed: int = 0, benchmark: str = "shekel", **overrides) -> VecPatrolEnv:
    """A VecPatrolEnv on `mask` with the Myopic estimator; overrides are EnvConfig fields."""
    cfg = dataclasses.replace(EnvConfig(map="test"), **overrides)
    lake = Lake(mask=np.asarray(mask, dtype=bool), name="test")
    truth = make_ground_truth(benchmark, lake.mask, cfg.batch, dynamic=cfg.dynamic)
    est = MyopicEstimator(lake.mask, cfg.batch, radius=cfg.estimator_radius)
    return VecPatrolEnv(cfg, lake, truth, est, seed=seed)
