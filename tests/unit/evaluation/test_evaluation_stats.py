"""Mean ± CI, per-step curves, Wilcoxon tables and the coverage KDE against scipy directly."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from distpatrol.env.metrics import METRICS
from distpatrol.evaluation.runner import MethodLog
from distpatrol.evaluation.stats import (
    ci_factor,
    coverage_density,
    mean_ci,
    paired_wilcoxon,
    step_curve,
    summarise,
    wilcoxon_table,
)

SCORES = {
    "a": np.array([0.48, 0.47, 0.50, 0.49, 0.46, 0.51]),
    "b": np.array([0.45, 0.46, 0.47, 0.44, 0.45, 0.49]),
    "c": np.array([0.48, 0.47, 0.50, 0.49, 0.46, 0.51]),  # = a
}


def fake_log(name: str, score: np.ndarray, seeds=None) -> MethodLog:
    """A MethodLog whose final metrics are `score` (r2 = 1 - score)."""
    final = {k: np.zeros(len(score)) for k in METRICS}
    final["score"], final["r2"] = score, 1.0 - score
    return MethodLog(
        method=name, seeds=np.arange(len(score), dtype=np.uint64) if seeds is None else seeds,
        steps={k: v[:, None] for k, v in final.items()}, final=final, agent_steps=60, wall_s=2.0,
        monitored=np.zeros((2, 2), dtype=np.int64), visited=np.zeros((0, 2), dtype=np.int16),
    )


def test_mean_ci_is_student_t_or_normal():
    v = SCORES["a"]
    mean, half = mean_ci(v)
    assert mean == pytest.approx(v.mean())
    assert half == pytest.approx(stats.t.ppf(0.975, len(v) - 1) * stats.sem(v))
    lo, hi = stats.t.interval(0.95, len(v) - 1, loc=v.mean(), scale=stats.sem(v))
    assert (mean - half, mean + half) == pytest.approx((lo, hi))
    assert mean_ci(v, normal=True)[1] == pytest.approx(1.96 * stats.sem(v))
    assert np.isnan(mean_ci(np.array([0.4]))[1])
    assert np.isnan(ci_factor(1)) and ci_factor(2) == pytest.approx(stats.t.ppf(0.975, 1))


def test_step_curve_ignores_padding():
    values = np.array([[1.0, 2.0, 3.0], [3.0, 4.0, np.nan], [5.0, np.nan, np.nan]])
    mean, half = step_curve(values)
    np.testing.assert_allclose(mean, [3.0, 3.0, 3.0])
    assert half[0] == pytest.approx(mean_ci(values[:, 0])[1])
    assert half[1] == pytest.approx(mean_ci(values[:2, 1])[1])
    assert np.isnan(half[2])


def test_wilcoxon_matches_scipy_and_handles_equal_samples():
    a, b = SCORES["a"], SCORES["b"]
    expected = stats.wilcoxon(a, b, alternative="two-sided")
    assert paired_wilcoxon(a, b) == pytest.approx((expected.statistic, expected.pvalue))
    assert paired_wilcoxon(a, a.copy()) == (0.0, 1.0)
    rows = wilcoxon_table({k: fake_log(k, v) for k, v in SCORES.items()})
    assert [(r["metric"], r["method_a"], r["method_b"]) for r in rows] == [
        (m, x, y) for m in ("score", "r2") for x, y in (("a", "b"), ("a", "c"), ("b", "c"))
    ]
    first = rows[0]
    assert first["p_value"] == pytest.approx(expected.pvalue)
    assert first["mean_difference"] == pytest.approx((a - b).mean())
    assert first["episodes"] == 6
    assert rows[1]["p_value"] == 1.0  # a and c are identical
    assert rows[3]["p_value"] == pytest.approx(stats.wilcoxon(1 - a, 1 - b).pvalue)


def test_wilcoxon_refuses_unpaired_logs():
    logs = {"a": fake_log("a", SCORES["a"]), "b": fake_log("b", SCORES["b"], seeds=np.arange(1, 7, dtype=np.uint64))}
    with pytest.raises(ValueError, match="same episodes"):
        wilcoxon_table(logs)


def test_summarise_reports_every_metric():
    summary = summarise({k: fake_log(k, v) for k, v in SCORES.items()})
    assert list(summary) == ["a", "b", "c"]
    row = summary["b"]
    assert row["episodes"] == 6 and row["agent_steps_per_s"] == pytest.approx(30.0)
    assert (row["score"]["mean"], row["score"]["ci95"]) == pytest.approx(mean_ci(SCORES["b"]))
    assert row["r2"]["mean"] == pytest.approx(1 - SCORES["b"].mean())
    assert set(row) >= {"mean_idleness", "coverage"}


def test_coverage_density_is_scotts_kde_on_water():
    mask = np.zeros((12, 14), dtype=bool)
    mask[1:-1, 2:-2] = True
    rng = np.random.default_rng(0)
    positions = np.argwhere(mask)[rng.integers(0, mask.sum(), 300)]
    density = coverage_density(mask, positions)
    kde = stats.gaussian_kde(positions.T.astype(float), bw_method="scott")
    np.testing.assert_allclose(density[mask], kde(np.argwhere(mask).T.astype(float)))
    assert np.isnan(density[~mask]).all()


def test_coverage_density_falls_back_to_counts_when_degenerate():
    mask = np.ones((4, 5), dtype=bool)
    positions = np.array([[1, 1], [1, 2], [1, 3], [1, 3]])  # one row: singular covariance
    density = coverage_density(mask, positions)
    assert density[1, 3] == pytest.approx(0.5) and density[1, 1] == pytest.approx(0.25)
    assert density[0].sum() == 0.0
