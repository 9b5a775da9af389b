"""NRPP missions over B lakes at once, recorded as the VAE-UNet's inputs and the ground truth at a few steps."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from distpatrol.agents.heuristics.nrpp import NRPPlanner
from distpatrol.benchmarks import configured_ground_truth
from distpatrol.config.schema import BenchmarkConfig, EnvConfig
from distpatrol.env.patrolling import VecPatrolEnv
from distpatrol.maps import Lake
from distpatrol.models.sample_map import SampleMap

#: The paper's benchmarks (Tables 5, 4 and 6), as datasets and model comparisons name them -> (env.benchmark, env.dynamic).
BENCHMARKS = {"shekel": ("shekel", False), "algae_bloom": ("algae_bloom", False), "algae_bloom_dynamic": ("algae_bloom", True)}


class Snapshots(NamedTuple):
    """What B missions recorded, uint8: masks as 0/1, maps as round(255 x value)."""

    visited: np.ndarray
    """(B, S, H, W) visit masks M^t after each snapshot step."""
    samples: np.ndarray
    """(B, S, H, W) sample maps Y^t (last measured value per cell) after each snapshot step."""
    truth: np.ndarray
    """(B, T, H, W) ground truth: T = 1 when static, else the field at each snapshot step (T = S)."""


def snapshot_steps(mission_steps: int, snapshots: int) -> np.ndarray:
    """`snapshots` distinct fleet steps spread evenly over 1..mission_steps, the last one at the mission's end."""
    if not 1 <= snapshots <= mission_steps:
        raise ValueError(f"need 1 <= snapshots <= mission_steps, got {snapshots} snapshots of a {mission_steps}-step mission")
    return np.rint(np.linspace(mission_steps / snapshots, mission_steps, snapshots)).astype(np.int64)


def dataset_env_config(env: EnvConfig, benchmark: str, *, agents: int, mission_steps: int, batch: int) -> EnvConfig:
    """The env of the dataset missions: `agents` vehicles from random starts, a budget that outlasts the mission.

    The distance budget is raised to 2 x movement_length per step, more than any move costs, so no
    vehicle stops before `mission_steps`; fixed start positions are dropped so every ground truth
    gets its own random starts; the estimator is the `SampleMap` itself.
    """
    name, dynamic = BENCHMARKS[benchmark]
    return dataclasses.replace(
        env, benchmark=name, dynamic=dynamic, n_agents=agents, batch=batch, start_positions=(),
        max_distance=float(max(env.max_distance, 2 * env.movement_length * mission_steps)),
        estimator="myopic", estimator_weights="",
    )


def mission_env(env: EnvConfig, bench: BenchmarkConfig, lake: Lake) -> VecPatrolEnv:
    """A VecPatrolEnv of env.batch lakes whose estimator is a `SampleMap`."""
    return VecPatrolEnv(env, lake, configured_ground_truth(env, bench, lake.mask), SampleMap(lake.mask, env.batch))


def record_missions(env: VecPatrolEnv, seeds: np.ndarray, steps: np.ndarray, *, planner_seed: int = 0) -> Snapshots:
    """Run one NRPP mission per lake (lake i from seeds[i]) up to steps[-1] fleet steps; snapshot after each of `steps`."""
    if len(seeds) != env.batch:
        raise ValueError(f"{len(seeds)} seeds for an env of {env.batch} lakes")
    maps: SampleMap = env.estimator
    index = np.arange(env.batch)
    env.reset(index, seeds=np.asarray(seeds, dtype=np.uint64))
    planner = NRPPlanner(env, seed=planner_seed)
    planner.reset(index)
    shape = (env.batch, len(steps), env.height, env.width)
    visited, samples = np.zeros(shape, np.uint8), np.zeros(shape, np.uint8)
    truths = [quantise(env.ground_truth.field)]
    wanted = {int(t): k for k, t in enumerate(steps)}
    for t in range(1, int(steps[-1]) + 1):
        env.step(planner.act(env))
        if t in wanted:
            visited[:, wanted[t]] = maps.visited
            samples[:, wanted[t]] = quantise(maps.predict())
            if env.ground_truth.dynamic:
                truths.append(quantise(env.ground_truth.field))
    truth = np.stack(truths[1:] if env.ground_truth.dynamic else truths, axis=1)
    return Snapshots(visited, samples, truth)


def quantise(values: np.ndarray) -> np.ndarray:
    """Values in [0, 1] as uint8 round(255 x value)."""
    return np.rint(np.clip(values, 0.0, 1.0) * 255.0).astype(np.uint8)



def benchmark_of(env: EnvConfig) -> str:
    """The dataset benchmark name of an env config (algae_bloom_dynamic for a dynamic algae bloom)."""
    return "algae_bloom_dynamic" if env.benchmark == "algae_bloom" and env.dynamic else env.benchmark
