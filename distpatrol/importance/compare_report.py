"""The model comparison's files: per-step errors, Tables 4-6, Wilcoxon tests, Figs. 7 and 8, summary.json."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from distpatrol.config.load import dump_config
from distpatrol.importance.compare import ERRORS, FRACTIONS, Comparison
from distpatrol.viz.tables import write_rows

#: Columns of errors.csv: one row per model, episode and step (0 = at reset) while the mission runs.
ERROR_COLUMNS = ("model", "episode", "seed", "step", "samples", *ERRORS)
#: Columns of tables.csv: one row per model and metric.
TABLE_COLUMNS = ("model", "metric", *(f"{p}_{s}" for p in ("p33", "p66", "p100") for s in ("mean", "ci95")), "episodes")
#: Columns of wilcoxon.csv: one row per metric, mission point and model compared with the best.
WILCOXON_COLUMNS = ("metric", "percent", "best", "other", "episodes", "mean_difference", "statistic", "p_value")
#: Columns of update_times.csv (Fig. 8): one row per fresh prediction.
TIME_COLUMNS = ("model", "batch", "step", "samples", "lakes", "ms")
#: Headers of the metrics; lower is better except for R².
LABELS = {"rmse": "RMSE", "weighted_rmse": "weighted RMSE", "r2": "R²"}
HIGHER_IS_BETTER = {"r2"}


def mean_ci95(values: np.ndarray) -> tuple[float, float]:
    """Mean and Student-t 95 % half-width of the finite values (NaN half-width for fewer than 2)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return math.nan, math.nan
    if len(v) < 2:
        return float(v.mean()), math.nan
    return float(v.mean()), float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))


def curve(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-step mean and 95 % half-width of (E, T) values over the episodes still running (non-NaN)."""
    pairs = [mean_ci95(column) for column in values.T]
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


def table_rows(comp: Comparison) -> list[dict]:
    """tables.csv: mean and 95 % CI of every metric at 33 / 66 / 100 % of the missions, per model."""
    rows = []
    for metric in ERRORS:
        for m in comp.models:
            row = {"model": m, "metric": metric, "episodes": len(comp.seeds)}
            for p, column in zip(("p33", "p66", "p100"), comp.at(m, metric).T, strict=True):
                row[f"{p}_mean"], row[f"{p}_ci95"] = mean_ci95(column)
            rows.append(row)
    return rows


def wilcoxon_rows(comp: Comparison) -> list[dict]:
    """Two-sided Wilcoxon signed-rank test of the best model (by mean) against every other, per metric and point."""
    rows = []
    for metric in ERRORS:
        values = {m: comp.at(m, metric) for m in comp.models}
        for j, fraction in enumerate(FRACTIONS):
            means = {m: np.nanmean(v[:, j]) for m, v in values.items()}
            pick = max if metric in HIGHER_IS_BETTER else min
            best = pick(means, key=means.get)
            for other in comp.models:
                if other == best:
                    continue
                a, b = values[other][:, j], values[best][:, j]
                ok = np.isfinite(a) & np.isfinite(b)
                statistic, p = _wilcoxon(a[ok], b[ok])
                rows.append({
                    "metric": metric, "percent": round(100 * fraction), "best": best, "other": other, "episodes": int(ok.sum()),
                    "mean_difference": float(np.mean(a[ok] - b[ok])) if ok.any() else math.nan,
                    "statistic": statistic, "p_value": p,
                })
    return rows


def _wilcoxon(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Statistic and p-value of scipy's two-sided signed-rank test of a - b; (0, 1) when no difference is non-zero."""
    if len(a) == 0 or not np.any(a != b):
        return 0.0, 1.0
    result = stats.wilcoxon(a, b, alternative="two-sided")
    return float(result.statistic), float(result.pvalue)


def write_report(comp: Comparison, out: Path, cfg) -> dict:
    """Write every file of the comparison into `out` and return summary.json's content."""
    from distpatrol.viz.models import render_errors, render_update_times

    out.mkdir(parents=True, exist_ok=True)
    s = comp.settings
    title = f"{s['benchmark']} on {s['map']}, {s['n_agents']} NRPP agents, {s['episodes']} episodes"
    tables, tests = table_rows(comp), wilcoxon_rows(comp)
    files = {
        "errors": _write_errors(out / "errors.csv", comp),
        "tables_csv": write_rows(out / "tables.csv", TABLE_COLUMNS, tables),
        "wilcoxon": write_rows(out / "wilcoxon.csv", WILCOXON_COLUMNS, tests),
        "update_times_csv": write_rows(out / "update_times.csv", TIME_COLUMNS, _time_rows(comp)),
        "errors_png": render_errors(
            out / "errors.png", {m: {k: curve(comp.errors[m][k]) for k in ("rmse", "weighted_rmse")} for m in comp.models},
            title=title,
        ),
        "update_times_png": render_update_times(
            out / "update_times.png", {m: (t[:, 2], t[:, 4]) for m, t in comp.timings.items()},
            title=f"{title}\ntime of one update + predict per lake",
        ),
    }
    (out / "config.yaml").write_text(dump_config(cfg))
    files["config"] = out / "config.yaml"
    same = len(set(comp.digests.values())) == 1
    summary = {
        **s,
        "models": comp.models,
        "tables": {m: {r["metric"]: {p: [r[f"{p}_mean"], r[f"{p}_ci95"]] for p in ("p33", "p66", "p100")}
                       for r in tables if r["model"] == m} for m in comp.models},
        "wilcoxon": tests,
        "update_ms": {m: _time_summary(t) for m, t in comp.timings.items()},
        "wall_s": comp.wall_s,
        "sample_stream": {"digests": comp.digests, "identical": same,
                          "samples": {m: int(_final(comp.samples[m], comp.lengths).sum()) for m in comp.models}},
    }
    (out / "tables.md").write_text(_markdown(summary))
    files["tables_md"] = out / "tables.md"
    summary["files"] = {k: str(v) for k, v in files.items()}
    summary = _finite(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def _final(values: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(E,) value of (E, T) at each mission's last step."""
    return np.take_along_axis(values, lengths[:, None], axis=1)[:, 0]


def _time_summary(rows: np.ndarray) -> dict:
    """Median and 90th percentile of the per-lake update times, and the largest M timed."""
    ms = rows[:, 4]
    return {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90)), "max_samples": float(rows[:, 2].max()),
            "timed": int(len(ms))}


def _time_rows(comp: Comparison) -> list[dict]:
    """update_times.csv rows."""
    return [
        {"model": m, "batch": int(r[0]), "step": int(r[1]), "samples": float(r[2]), "lakes": int(r[3]), "ms": float(r[4])}
        for m, rows in comp.timings.items() for r in rows
    ]


def _write_errors(path: Path, comp: Comparison) -> Path:
    """errors.csv: every metric at every step of every mission for every model (no padding rows)."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(ERROR_COLUMNS)
        for m in comp.models:
            table = np.stack([comp.errors[m][k] for k in ERRORS], axis=-1)
            for e, (seed, length) in enumerate(zip(comp.seeds, comp.lengths, strict=True)):
                for t in range(int(length) + 1):
                    writer.writerow([m, e, int(seed), t, int(comp.samples[m][e, t]), *(repr(float(v)) for v in table[e, t])])
    return path


def _markdown(summary: dict) -> str:
    """tables.md: one table per metric in the layout of Tables 4-6, the Wilcoxon tests and what was run."""
    lo, hi = summary["seeds"]
    steps_lo, steps_hi = summary["mission_steps"]
    lines = [
        f"# Importance models: {summary['benchmark']} on {summary['map']}",
        "",
        f"{summary['episodes']} paired episodes (seeds {lo}..{hi}) of {summary['n_agents']} NRPP agents, "
        f"missions of {steps_lo}-{steps_hi} steps; every model got the same samples "
        f"({'identical stream digests' if summary['sample_stream']['identical'] else 'DIGESTS DIFFER'}). "
        f"Error at 33 / 66 / 100 % = the value at step {summary['table_steps']}; "
        f"mean and half-width of the {summary['ci']}.",
        "",
        f"- weighted RMSE: {summary['weighted_rmse']}",
        f"- R²: {summary['r2']}",
        f"- GP: {summary['gp_cadence']}",
    ]
    if summary["vae"] is not None:
        kept = "the measured value at measured cells" if summary["vae_keep_measured"] else "the network's value everywhere"
        lines.append(f"- VAE-UNet: {summary['vae']}, its estimate the mean of {summary['vae_samples']} prior draw(s), "
                     f"{kept}")
    lines += [f"- {m} skipped: {why}" for m, why in summary["skipped"].items()]
    lines += [f"- **warning**: {warning}" for warning in summary.get("warnings", [])]
    for metric in ERRORS:
        lines += [
            "",
            f"## {LABELS[metric]}",
            "",
            "| Model | 33 % μ | CI (95 %) | 66 % μ | CI (95 %) | 100 % μ | CI (95 %) |",
            "|---|---|---|---|---|---|---|",
        ]
        for m in summary["models"]:
            cells = [f"{mean:.4f} | ± {half:.4f}" for mean, half in summary["tables"][m][metric].values()]
            lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Wilcoxon signed-rank tests (two-sided, paired episodes): best model against each other",
        "",
        "| Metric | at | best | other | mean other − best | p |",
        "|---|---|---|---|---|---|",
    ]
    for r in summary["wilcoxon"]:
        numbers = f"{r['mean_difference']:+.4f}", f"{r['p_value']:.3g}"
        cells = (LABELS[r["metric"]], f"{r['percent']} %", r["best"], r["other"], *numbers)
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Time of one update + predict per lake (ms)", "", "| Model | median | p90 | largest M |"]
    lines.append("|---|---|---|---|")
    for m, t in summary["update_ms"].items():
        lines.append(f"| {m} | {t['median']:.3f} | {t['p90']:.3f} | {t['max_samples']:.0f} |")
    return "\n".join(lines) + "\n"


def _finite(value):
    """`value` with every NaN or infinite float, at any depth of dicts and lists, made None (strict JSON)."""
    match value:
        case dict():
            return {key: _finite(item) for key, item in value.items()}
        case list() | tuple():
            return [_finite(item) for item in value]
        case float() if not math.isfinite(value):
            return None
    return value
