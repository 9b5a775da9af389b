"""Pictures of a patrolling episode: fleet paths over the importance and idleness maps, coverage heat map."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LAND = "#d9cfb8"


def _on_water(values: np.ndarray, mask: np.ndarray) -> np.ma.MaskedArray:
    """Hide land so it shows the background colour."""
    return np.ma.masked_where(~mask, values)


def _panel(ax, values, mask, title, cmap, vmin=0.0, vmax=1.0):
    ax.set_facecolor(LAND)
    im = ax.imshow(_on_water(values, mask), cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_title(title, fontsize=10)
    ax.set_xticks([])
    ax.set_yticks([])
    return im


def _paths(ax, paths: np.ndarray) -> None:
    """Draw (T, N, 2) paths, one colour per agent, start as a circle and end as a triangle."""
    colours = plt.cm.tab10(np.arange(paths.shape[1]) % 10)
    for i in range(paths.shape[1]):
        ax.plot(paths[:, i, 1], paths[:, i, 0], "-", color=colours[i], lw=1.2, alpha=0.9, label=f"asv_{i}")
        ax.plot(paths[0, i, 1], paths[0, i, 0], "o", color=colours[i], ms=5, mec="k", mew=0.6)
        ax.plot(paths[-1, i, 1], paths[-1, i, 0], "^", color=colours[i], ms=6, mec="k", mew=0.6)


def render_episode(
    path: Path, mask: np.ndarray, paths: np.ndarray, truth: np.ndarray, estimate: np.ndarray,
    idleness: np.ndarray, *, title: str, w_max: float = 1.0,
) -> Path:
    """Three panels: true importance, estimated importance and final idleness, each with the fleet's paths."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6), constrained_layout=True)
    panels = (
        (truth, "true importance $\\omega_1$", "viridis", 1.0),
        (estimate, "estimated importance $\\hat\\omega$", "viridis", 1.0),
        (idleness, "final idleness $w$", "magma", w_max),
    )
    for ax, (values, name, cmap, vmax) in zip(axes, panels):
        im = _panel(ax, values, mask, name, cmap, vmax=vmax)
        _paths(ax, paths)
        fig.colorbar(im, ax=ax, shrink=0.8)
    axes[0].legend(loc="lower left", fontsize=7, framealpha=0.8)
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def render_coverage(path: Path, mask: np.ndarray, visits: np.ndarray, *, title: str) -> Path:
    """Heat map of how many times each water cell was monitored, summed over episodes."""
    fig, ax = plt.subplots(figsize=(5.6, 4.8), constrained_layout=True)
    im = _panel(ax, visits, mask, title, "inferno", vmax=max(float(visits.max()), 1.0))
    fig.colorbar(im, ax=ax, shrink=0.85, label="visits")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def render_fleet(path: Path, mask: np.ndarray, paths: np.ndarray, truth: np.ndarray, *, title: str) -> Path:
    """One panel: the lake's importance map with the fleet's paths (the README picture)."""
    fig, ax = plt.subplots(figsize=(6, 5.2), constrained_layout=True)
    im = _panel(ax, truth, mask, title, "viridis")
    _paths(ax, paths)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.8)
    fig.colorbar(im, ax=ax, shrink=0.85, label="importance")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
