"""Rewards of a fleet move: the paper's Eq. 8 and the authors' code variant."""

from __future__ import annotations

import numpy as np


def paper_reward(
    idleness: np.ndarray, omega_hat: np.ndarray, omega0: float, rho: np.ndarray, cells: np.ndarray, in_n: np.ndarray
) -> np.ndarray:
    """Eq. 8: r_j = sum over v in N(p_j) of w(v) * (omega0 + omega_hat(v)) / rho(v); shape (B, N).

    `idleness` is taken before the visit resets it; `cells` are flat indices into (B, H, W) of each
    agent's neighbourhood offsets and `in_n` marks the ones that belong to N(p_j).
    """
    w = idleness.ravel()[cells]
    omega = omega0 + omega_hat.ravel()[cells]
    share = np.maximum(rho.ravel()[cells], 1)
    return np.where(in_n, w * omega / share, 0.0).sum(axis=2)


def reference_reward(
    idleness: np.ndarray, omega_hat: np.ndarray, omega0: float, cells: np.ndarray, in_n: np.ndarray
) -> np.ndarray:
    """The authors' code: 100 * (sum dw / S) * (sum omega_hat / S + omega0), S = all agents' disc sizes."""
    s = np.maximum(in_n.sum(axis=(1, 2)), 1)[:, None]
    w_sum = np.where(in_n, idleness.ravel()[cells], 0.0).sum(axis=2)
    g_sum = np.where(in_n, omega_hat.ravel()[cells], 0.0).sum(axis=2)
    return 100.0 * (w_sum / s) * (g_sum / s + omega0)
