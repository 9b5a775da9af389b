"""The training curve: episode score and return, evaluation scores, and the loss."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    if len(values) < window or window < 2:
        return values
    kernel = np.ones(window) / window
    head = np.array([values[: i + 1].mean() for i in range(window - 1)])
    return np.concatenate([head, np.convolve(values, kernel, mode="valid")])


def render_training(
    path: Path, episodes: list[dict], evaluations: list[dict], updates: list[dict], *, baselines: dict[str, float] | None = None,
    title: str = "training",
) -> Path:
    """Three panels over training: final score per episode (lower is better), return, and loss."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    ep = np.array([e["episode"] for e in episodes])
    window = max(1, len(ep) // 50)
    for ax, key, name in ((axes[0], "score", "final score w×(ω0+ω1)  (lower is better)"), (axes[1], "return", "mean agent return")):
        values = np.array([e[key] for e in episodes], dtype=float)
        ax.plot(ep, values, ".", ms=2, alpha=0.25, color="tab:blue")
        ax.plot(ep, _smooth(values, window), color="tab:blue", lw=1.5, label=f"training (mean of {window})")
        ax.set_xlabel("episode")
        ax.set_title(name, fontsize=10)
    if evaluations:
        axes[0].plot([e["episode"] for e in evaluations], [e["score"] for e in evaluations], "o-", color="tab:red", label="greedy evaluation")
    for i, (label, value) in enumerate((baselines or {}).items()):
        axes[0].axhline(value, ls="--", lw=1, color=plt.cm.Dark2(i), label=label)
    axes[0].legend(fontsize=8)
    if updates:
        axes[2].plot([u["updates"] for u in updates], [u["loss"] for u in updates], color="tab:purple", lw=1)
        axes[2].set_yscale("log")
    axes[2].set_xlabel("update")
    axes[2].set_title("TD loss", fontsize=10)
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
