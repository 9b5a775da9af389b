"""Per-step, per-lake metrics of patrolling and of the importance estimate."""

from __future__ import annotations

import numpy as np

#: Names of the metrics returned by step_metrics, each a (B,) array.
METRICS = (
    "score",
    "mean_idleness",
    "weighted_idleness",
    "coverage",
    "rmse",
    "weighted_rmse",
    "r2",
    "distance",
    "active",
    "stays",
    "steps",
)


def step_metrics(env) -> dict[str, np.ndarray]:
    """Metrics of every lake after a step.

    score: mean over water cells of w * (score_omega0 + omega1), the normalised objective of Eq. 2
    (omega1 = the true importance; with score_omega0 = 1 it is mean idleness plus the weighted term,
    the scale of the paper's Tables 8-9, 0.40-0.49). weighted_idleness: mean of w * omega1.
    coverage: fraction of water cells monitored at least once. rmse, weighted_rmse (weights
    clip(omega1, 0.1, 1)) and r2 compare the estimate with the truth over water.
    """
    n = len(env.water_flat)
    w = env.idleness  # 0 on land, like the truth and the estimate
    truth = env.ground_truth.field
    err2 = (env.estimator.predict() - truth) ** 2
    axes = (1, 2)
    t_sum = truth.sum(axis=axes, dtype=np.float64)
    spread = (truth * truth).sum(axis=axes, dtype=np.float64) - t_sum * t_sum / n
    err_sum = err2.sum(axis=axes, dtype=np.float64)
    # weights clip(omega1, 0.1, 1) over water: land cells add 0.1 each to the full-array sum
    n_land = w.shape[1] * w.shape[2] - n
    weighted = (np.maximum(truth, 0.1) * err2).sum(axis=axes, dtype=np.float64)
    weight_sum = np.maximum(truth, 0.1).sum(axis=axes, dtype=np.float64) - 0.1 * n_land
    w_sum = w.sum(axis=axes, dtype=np.float64)
    wt_sum = (w * truth).sum(axis=axes, dtype=np.float64)
    return {
        "score": (env.cfg.score_omega0 * w_sum + wt_sum) / n,
        "mean_idleness": w_sum / n,
        "weighted_idleness": wt_sum / n,
        "coverage": env.covered.sum(axis=axes) / n,
        "rmse": np.sqrt(err_sum / n),
        "weighted_rmse": np.sqrt(weighted / weight_sum),
        "r2": 1.0 - err_sum / np.where(spread > 1e-12, spread, np.inf),
        "distance": env.distance.mean(axis=1),
        "active": env.active.sum(axis=1),
        "stays": env.stays.copy(),
        "steps": env.steps.copy(),
    }
