"""Pictures of the importance-model comparison: errors over the mission (Fig. 7) and update time against M (Fig. 8)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from distpatrol.viz.evaluation import render_curves  # noqa: E402

#: Panels of the error plot: metric key and axis label (paper Fig. 7).
ERROR_PANELS = (("rmse", "RMSE"), ("weighted_rmse", "weighted RMSE"))
#: Bins of M in the update-time plot.
TIME_BINS = 20


def render_errors(path: Path, curves: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]], *, title: str) -> Path:
    """RMSE and weighted RMSE against the measurement step: curves[model][metric] = (mean, CI half-width)."""
    return render_curves(path, curves, ERROR_PANELS, title=title, xlabel="measurement step", from_zero=True)


def render_update_times(path: Path, times: Mapping[str, tuple[np.ndarray, np.ndarray]], *, title: str) -> Path:
    """Update time against the samples M: times[model] = (M, ms) per timed update; points and binned medians, log scale."""
    fig, ax = plt.subplots(figsize=(7.5, 4.6), constrained_layout=True)
    top = max((float(np.max(m)) for m, _ in times.values() if len(m)), default=1.0)
    edges = np.linspace(0.0, top, TIME_BINS + 1)
    for i, (model, (samples, ms)) in enumerate(times.items()):
        colour = f"C{i % 10}"
        samples, ms = np.asarray(samples, dtype=np.float64), np.asarray(ms, dtype=np.float64)
        if not len(ms):
            continue
        ax.scatter(samples, ms, s=4, color=colour, alpha=0.3, lw=0)
        which = np.clip(np.digitize(samples, edges) - 1, 0, TIME_BINS - 1)
        filled = np.unique(which)
        centres = (edges[filled] + edges[filled + 1]) / 2
        medians = [np.median(ms[which == i]) for i in filled]
        ax.plot(centres, medians, color=colour, lw=1.8, marker="o", ms=3, label=f"{model} (median {np.median(ms):.3g} ms)")
    ax.set_yscale("log")
    ax.set_xlabel("samples M")
    ax.set_ylabel("ms per update + predict")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
