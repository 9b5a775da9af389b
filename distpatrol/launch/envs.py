"""Build a VecPatrolEnv with its lake, ground truth and estimator from the config."""

from __future__ import annotations

from distpatrol.benchmarks import make_ground_truth
from distpatrol.config.schema import BenchmarkConfig, EnvConfig
from distpatrol.env.patrolling import VecPatrolEnv
from distpatrol.maps import load_lake
from distpatrol.models.registry import make_estimator


def make_vec_env(env: EnvConfig, bench: BenchmarkConfig | None = None, *, seed: int = 0) -> VecPatrolEnv:
    """A vectorized environment of env.batch lakes as the config describes."""
    bench = bench or BenchmarkConfig()
    lake = load_lake(env.map, cell_size_m=env.cell_size_m)
    params = {"max_peaks": bench.max_peaks} if env.benchmark == "shekel" else {
        "max_blooms": bench.max_blooms,
        "dt": bench.dt,
    }
    truth = make_ground_truth(env.benchmark, lake.mask, env.batch, dynamic=env.dynamic, **params)
    estimator = make_estimator(env.estimator, lake.mask, env.batch, radius=env.estimator_radius)
    return VecPatrolEnv(env, lake, truth, estimator, seed=seed)
