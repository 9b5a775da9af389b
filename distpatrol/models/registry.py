"""Build an importance estimator by name."""

from __future__ import annotations

import numpy as np

from distpatrol.models.myopic import MyopicEstimator

ESTIMATORS = ("myopic",)


def make_estimator(name: str, mask: np.ndarray, batch: int, *, radius: float = 2.0):
    """The estimator `name` for B lakes sharing the water `mask`."""
    if name == "myopic":
        return MyopicEstimator(mask, batch, radius=radius)
    raise ValueError(f"unknown estimator {name!r}; known: {', '.join(ESTIMATORS)}")
