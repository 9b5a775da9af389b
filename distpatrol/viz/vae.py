"""VAE-UNet training pictures: the loss curves, and inputs / prediction / ground truth side by side (paper Fig. 6)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from distpatrol.viz.benchmark import COLORMAP, LAND_COLOUR  # noqa: E402

#: Loss terms drawn in the left panel: CSV column -> label.
TERMS = {"loss": "total (Eq. 12)", "recon": "reconstruction", "kl": "KL", "perceptual": "perceptual"}


def render_vae_curves(path: str | Path, history: Sequence[dict], *, title: str = "VAE-UNet training") -> Path:
    """Two panels per epoch: the mean training loss terms, and the validation MSE (prior branch) beside the training reconstruction."""
    epochs = [row["epoch"] for row in history]
    fig, (terms, val) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for key, label in TERMS.items():
        values = np.array([row[key] for row in history], dtype=float)
        if np.all(values > 0):
            terms.plot(epochs, values, "o-", ms=3, label=label)
    terms.set_yscale("log")
    terms.set_title("training loss terms (unweighted, total weighted)", fontsize=10)
    val.plot(epochs, [row["val_mse"] for row in history], "o-", ms=3, color="tab:red", label="validation MSE (prior)")
    val.plot(epochs, [row["recon"] for row in history], "o--", ms=3, color="tab:blue", label="training MSE (posterior)")
    val.set_title("MSE over water", fontsize=10)
    for ax in (terms, val):
        ax.set_xlabel("epoch")
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def render_vae_examples(
    path: str | Path,
    visited: np.ndarray,
    samples: np.ndarray,
    prediction: np.ndarray,
    truth: np.ndarray,
    mask: np.ndarray,
    *,
    labels: Sequence[str],
    title: str = "VAE-UNet inputs, prediction and ground truth",
) -> Path:
    """One row per example, (n, H, W) arrays each: visit mask, sample map, prediction and ground truth on the lake."""
    mask = np.asarray(mask, dtype=bool)
    n = len(visited)
    h, w = mask.shape
    size = 2.6 * w / max(h, w), 2.6 * h / max(h, w)
    fig, axes = plt.subplots(n, 4, figsize=(4 * size[0] + 1.0, n * size[1] + 0.8), squeeze=False, constrained_layout=True)
    cmap = plt.get_cmap(COLORMAP).with_extremes(bad=LAND_COLOUR)
    grey = plt.get_cmap("gray").with_extremes(bad=LAND_COLOUR)
    heads = ("visit mask M", "sample map Y", "prediction", "ground truth")
    for i in range(n):
        maps = (visited[i], samples[i], prediction[i], truth[i])
        for j, (ax, image) in enumerate(zip(axes[i], maps, strict=True)):
            shown = ax.imshow(np.ma.masked_where(~mask, image), cmap=grey if j == 0 else cmap, vmin=0.0, vmax=1.0,
                              interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(heads[j], fontsize=9)
        axes[i, 0].set_ylabel(labels[i], fontsize=8)
    fig.colorbar(shown, ax=axes[:, 1:].ravel().tolist(), fraction=0.03, pad=0.02, label="importance")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
