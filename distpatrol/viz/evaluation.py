"""Pictures of a paired evaluation: metrics over the mission, coverage KDE per method, final scores."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from distpatrol.viz.simulation import LAND  # noqa: E402

#: Axis label of the patrolling score.
SCORE_LABEL = "$w \\times (\\omega_0 + \\omega_1)$"
#: Panels of the mission plot: metric key and axis label (paper Figs. 11-14).
MISSION_PANELS = (("score", SCORE_LABEL), ("r2", "$R^2$"))
#: Heat maps per row of the coverage figure.
DENSITY_COLUMNS = 3


def _colours(n: int) -> np.ndarray:
    """One tab10 colour per method."""
    return plt.cm.tab10(np.arange(n) % 10)


def render_mission(path: Path, curves: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]], *, title: str) -> Path:
    """Score and R² against the step: curves[method][metric] = (mean, CI half-width), a line and band each."""
    return render_curves(path, curves, MISSION_PANELS, title=title, xlabel="step")


def render_curves(
    path: Path, curves: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]], panels: tuple, *, title: str,
    xlabel: str, from_zero: bool = False, marks: Mapping[str, Mapping[str, float]] | None = None,
) -> Path:
    """One panel per (metric key, label) of `panels`: each method's mean over the mission with its CI band.

    curves[method][metric] = (mean, CI half-width), indexed by step; `from_zero` starts the y axes at 0;
    marks[method][metric] = a step drawn as a dashed line in the method's colour.
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(12, 4.4), constrained_layout=True)
    for ax, (key, label) in zip(axes, panels, strict=True):
        for colour, (method, by_metric) in zip(_colours(len(curves)), curves.items()):
            mean, half = by_metric[key]
            x = np.arange(len(mean))
            ax.plot(x, mean, color=colour, lw=1.5, label=method)
            ax.fill_between(x, mean - half, mean + half, color=colour, alpha=0.25, lw=0)
            if marks is not None:
                ax.axvline(marks[method][key], color=colour, lw=1.0, ls="--")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
        if from_zero:
            ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def render_density(path: Path, mask: np.ndarray, densities: Mapping[str, np.ndarray], *, title: str) -> Path:
    """A heat map per method of the monitoring intensity (KDE of visited positions) on one colour scale."""
    vmax = max(float(np.nanmax(d)) if np.isfinite(d).any() else 0.0 for d in densities.values()) or 1.0
    cols = min(len(densities), DENSITY_COLUMNS)
    rows = -(-len(densities) // cols)
    size = (max(6.0, 4.6 * cols), 4.4 * rows + 0.4)
    fig, axes = plt.subplots(rows, cols, figsize=size, constrained_layout=True, squeeze=False)
    for ax in axes.ravel()[len(densities) :]:
        ax.set_visible(False)
    for ax, (method, density) in zip(axes.ravel(), densities.items()):
        ax.set_facecolor(LAND)
        shown = np.ma.masked_where(~mask | np.isnan(density), density)
        im = ax.imshow(shown, cmap="inferno", vmin=0.0, vmax=vmax, interpolation="nearest")
        ax.set_title(method, fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, shrink=0.8, label="density")
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def render_finals(path: Path, finals: Mapping[str, np.ndarray], *, ylabel: str, title: str) -> Path:
    """Box plot of the per-episode final values of every method, the mean as a diamond."""
    fig, ax = plt.subplots(figsize=(max(4.0, 1.6 * len(finals) + 1.5), 4.4), constrained_layout=True)
    names = list(finals)
    data = [np.asarray(finals[m], dtype=np.float64) for m in names]
    mean_marker = {"marker": "D", "markerfacecolor": "w", "markeredgecolor": "k"}
    box = ax.boxplot(data, patch_artist=True, showmeans=True, meanprops=mean_marker)
    for patch, colour in zip(box["boxes"], _colours(len(names))):
        patch.set_facecolor(colour)
        patch.set_alpha(0.6)
    ax.set_xticks(np.arange(1, len(names) + 1), names, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(title, fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def render_by_size(
    path: Path, sizes: list[int], scores: Mapping[str, tuple[list[float], list[float]]], *, ylabel: str, title: str
) -> Path:
    """Each method's final score (mean and 95 % CI) against the fleet size."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4), constrained_layout=True)
    for colour, (method, (mean, half)) in zip(_colours(len(scores)), scores.items()):
        ax.errorbar(sizes, mean, yerr=half, color=colour, marker="o", capsize=3, lw=1.5, label=method)
    ax.set_xticks(sizes)
    ax.set_xlabel("agents")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
