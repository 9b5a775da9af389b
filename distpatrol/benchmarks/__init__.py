"""Ground truths that the boats sample (pure numpy, seedable): Shekel, the algae bloom and the authors' algae bloom."""

from __future__ import annotations

import numpy as np

from distpatrol.benchmarks.algae_bloom import AlgaeBloomGroundTruth
from distpatrol.benchmarks.algae_reference import ReferenceAlgaeBloomGroundTruth
from distpatrol.benchmarks.base import GroundTruth
from distpatrol.benchmarks.shekel import ShekelGroundTruth
from distpatrol.config.schema import BenchmarkConfig, EnvConfig

_CLASSES = {"shekel": ShekelGroundTruth, "algae_bloom": AlgaeBloomGroundTruth}
BENCHMARKS = tuple(_CLASSES)
"""Names accepted by ``make_ground_truth``."""


def make_ground_truth(name: str, mask: np.ndarray, batch: int, *, dynamic: bool = False, **params) -> GroundTruth:
    """Build the ground truth ``name`` for B = ``batch`` lakes on ``mask``; ``params`` go to its class."""
    if name not in _CLASSES:
        raise ValueError(f"unknown benchmark {name!r}; known benchmarks: {', '.join(BENCHMARKS)}")
    return _CLASSES[name](mask, batch, dynamic=dynamic, **params)


def configured_ground_truth(env: EnvConfig, bench: BenchmarkConfig, mask: np.ndarray) -> GroundTruth:
    """The ground truth of env.batch lakes on ``mask`` that ``env.benchmark``, ``env.dynamic`` and ``bench`` name."""
    if env.benchmark == "shekel":
        return make_ground_truth("shekel", mask, env.batch, dynamic=env.dynamic, max_peaks=bench.max_peaks)
    if bench.algae_model == "reference":
        return ReferenceAlgaeBloomGroundTruth(mask, env.batch, dynamic=env.dynamic)
    return make_ground_truth(env.benchmark, mask, env.batch, dynamic=env.dynamic, max_blooms=bench.max_blooms, dt=bench.dt)


__all__ = [
    "BENCHMARKS", "AlgaeBloomGroundTruth", "GroundTruth", "ReferenceAlgaeBloomGroundTruth", "ShekelGroundTruth",
    "configured_ground_truth", "make_ground_truth",
]
