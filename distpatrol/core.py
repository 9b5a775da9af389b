"""Protocols that join the layers: estimators of the importance map and fleet policies."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Estimator(Protocol):
    """Infers the importance map of B lakes from the samples taken so far.

    The environment drives it once per step::

        est.reset(index)                        # new episodes in lakes `index`
        est.update(rows, cols, values, valid)   # this step's samples, (B, K) each
        omega_hat = est.predict()               # (B, H, W) float32 in [0, 1], 0 on land
    """

    name: str

    def reset(self, index: np.ndarray) -> None:
        """Forget every sample of the lakes in `index`."""

    def update(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        """Add this step's samples; samples are ordered in time along the last axis."""

    def predict(self) -> np.ndarray:
        """Return the current estimate, shape (B, H, W)."""


@runtime_checkable
class Policy(Protocol):
    """Chooses one action per agent of every lake from the environment's current state.

    ``actions = policy.act(env)`` returns a (B, N) int array; inactive agents' entries are ignored.
    """

    name: str

    def reset(self, index: np.ndarray) -> None:
        """New episodes began in lakes `index`."""

    def act(self, env) -> np.ndarray:
        """Return actions for the env's current step."""
