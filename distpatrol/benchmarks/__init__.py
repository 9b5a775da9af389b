"""Ground truths that the boats sample (pure numpy, seedable): Shekel and algae bloom."""

from __future__ import annotations

import numpy as np

from distpatrol.benchmarks.algae_bloom import AlgaeBloomGroundTruth
from distpatrol.benchmarks.base import GroundTruth
from distpatrol.benchmarks.shekel import ShekelGroundTruth

_CLASSES = {"shekel": ShekelGroundTruth, "algae_bloom": AlgaeBloomGroundTruth}
BENCHMARKS = tuple(_CLASSES)
"""Names accepted by ``make_ground_truth``."""


def make_ground_truth(name: str, mask: np.ndarray, batch: int, *, dynamic: bool = False, **params) -> GroundTruth:
    """Build the ground truth ``name`` for B = ``batch`` lakes on ``mask``; ``params`` go to its class."""
    if name not in _CLASSES:
        raise ValueError(f"unknown benchmark {name!r}; known benchmarks: {', '.join(BENCHMARKS)}")
    return _CLASSES[name](mask, batch, dynamic=dynamic, **params)


__all__ = ["BENCHMARKS", "AlgaeBloomGroundTruth", "GroundTruth", "ShekelGroundTruth", "make_ground_truth"]
