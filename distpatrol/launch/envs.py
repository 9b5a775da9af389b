"""Build a VecPatrolEnv with its lake, ground truth and estimator from the config."""

from __future__ import annotations

from distpatrol.benchmarks import configured_ground_truth
from distpatrol.config.schema import BenchmarkConfig, EnvConfig
from distpatrol.env.patrolling import VecPatrolEnv
from distpatrol.errors import InputError
from distpatrol.maps import load_lake
from distpatrol.models.registry import estimator_options, make_estimator


def make_vec_env(env: EnvConfig, bench: BenchmarkConfig | None = None, *, seed: int = 0) -> VecPatrolEnv:
    """A vectorized environment of env.batch lakes as the config describes."""
    bench = bench or BenchmarkConfig()
    lake = load_lake(env.map, cell_size_m=env.cell_size_m)
    truth = configured_ground_truth(env, bench, lake.mask)
    model = None
    if env.estimator == "vae_unet":
        from distpatrol.models.vae_checkpoint import load_vae  # torch, only when asked for

        model, info = load_vae(env.estimator_weights)
        if tuple(info.get("map_shape", lake.mask.shape)) != lake.mask.shape:
            raise InputError(
                f"env.estimator_weights: {env.estimator_weights} was trained on {info['map_shape']} maps, "
                f"the lake {env.map!r} is {list(lake.mask.shape)}"
            )
    estimator = make_estimator(env.estimator, lake.mask, env.batch, model=model, seed=seed, **estimator_options(env))
    return VecPatrolEnv(env, lake, truth, estimator, seed=seed)
