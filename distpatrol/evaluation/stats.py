"""Statistics of paired episodes: mean ± 95 % CI, per-step curves, Wilcoxon tests, coverage KDE."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import combinations

import numpy as np
from scipy import stats

from distpatrol.evaluation.runner import MethodLog

#: Final metrics summarised per method: the two columns of Tables 8-9, then idleness and coverage.
SUMMARY_METRICS = ("score", "r2", "mean_idleness", "coverage")
#: Metrics compared pairwise by the Wilcoxon signed-rank test.
TESTED_METRICS = ("score", "r2")
#: z of a two-sided 95 % normal interval: the authors' scripts report 1.96 x standard error.
Z95 = 1.96


def ci_factor(n: np.ndarray | int, *, normal: bool = False) -> np.ndarray:
    """Factor of a two-sided 95 % CI half-width over n samples: t(n - 1), or 1.96 if normal; NaN for n < 2."""
    n = np.asarray(n, dtype=np.float64)
    dof = np.where(n >= 2, n - 1, 1.0)
    factor = np.full_like(n, Z95) if normal else stats.t.ppf(0.975, dof)
    return np.where(n >= 2, factor, np.nan)


def mean_ci(values: np.ndarray, *, normal: bool = False) -> tuple[float, float]:
    """Mean and 95 % CI half-width (factor x sample std / sqrt(n)) of a 1-D sample."""
    v = np.asarray(values, dtype=np.float64)
    sd = v.std(ddof=1) if len(v) > 1 else np.nan
    return float(v.mean()), float(ci_factor(len(v), normal=normal) * sd / np.sqrt(len(v)))


def step_curve(values: np.ndarray, *, normal: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-step mean and 95 % CI half-width of (E, T) values over the episodes still running (non-NaN)."""
    n = np.sum(~np.isnan(values), axis=0)
    total = np.nansum(values, axis=0)
    mean = np.divide(total, n, out=np.full(values.shape[1], np.nan), where=n > 0)
    dev2 = np.nansum((values - mean) ** 2, axis=0)
    sd = np.sqrt(np.divide(dev2, n - 1, out=np.full(values.shape[1], np.nan), where=n > 1))
    return mean, ci_factor(n, normal=normal) * sd / np.sqrt(np.maximum(n, 1))


def steps_within(values: np.ndarray, final: np.ndarray, fraction: float) -> np.ndarray:
    """(E,) first step at which each episode's (E, T) value comes within `fraction` of its final value (Fig. 13)."""
    close = np.abs(values - final[:, None]) <= fraction * np.abs(final[:, None])
    return np.argmax(close, axis=1)


def paired_wilcoxon(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Statistic and two-sided p-value of the Wilcoxon signed-rank test of a - b; (0, 1) when all differences are 0."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if np.all(a == b):
        return 0.0, 1.0
    result = stats.wilcoxon(a, b, alternative="two-sided")
    return float(result.statistic), float(result.pvalue)


def summarise(logs: Mapping[str, MethodLog], *, metrics: Sequence[str] = SUMMARY_METRICS, normal: bool = False) -> dict:
    """Per method: episodes, mean and 95 % CI of each final metric, agent steps and throughput."""
    out = {}
    for name, log in logs.items():
        row = {"episodes": log.episodes}
        for k in metrics:
            mean, half = mean_ci(log.final[k], normal=normal)
            row[k] = {"mean": mean, "ci95": half}
        row["agent_steps"] = log.agent_steps
        row["wall_s"] = log.wall_s
        row["agent_steps_per_s"] = log.agent_steps / max(log.wall_s, 1e-9)
        out[name] = row
    return out


def wilcoxon_table(logs: Mapping[str, MethodLog], *, metrics: Sequence[str] = TESTED_METRICS) -> list[dict]:
    """Wilcoxon signed-rank test between every pair of methods over the paired episodes, per metric."""
    rows = []
    for k in metrics:
        for a, b in combinations(logs, 2):
            x, y = logs[a].final[k], logs[b].final[k]
            if not np.array_equal(logs[a].seeds, logs[b].seeds):
                raise ValueError(f"{a} and {b} did not run the same episodes")
            statistic, p = paired_wilcoxon(x, y)
            rows.append({
                "metric": k, "method_a": a, "method_b": b, "episodes": len(x),
                "mean_difference": float(np.mean(x - y)), "statistic": statistic, "p_value": p,
            })
    return rows


def coverage_density(mask: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(H, W) Scott's-rule Gaussian KDE of (K, 2) visited positions on water (NaN on land); counts if degenerate."""
    water = np.argwhere(mask)
    density = np.full(mask.shape, np.nan)
    points = np.asarray(positions, dtype=np.float64)
    try:
        kde = stats.gaussian_kde(points.T, bw_method="scott")
        values = kde(water.T.astype(np.float64))
    except (np.linalg.LinAlgError, ValueError):
        counts = np.zeros(mask.shape)
        np.add.at(counts, (points[:, 0].astype(int), points[:, 1].astype(int)), 1.0)
        values = counts[mask] / max(len(points), 1)
    density[mask] = values
    return density
