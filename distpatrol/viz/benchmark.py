"""PNG renderings of ground-truth benchmarks: one heat map, or a strip of frames of a dynamic run."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from distpatrol.benchmarks import make_ground_truth  # noqa: E402

LAND_COLOUR = "#b8b2a7"
"""Neutral colour of land cells."""
COLORMAP = "viridis"
"""Perceptual colormap of the importance values on water."""


def benchmark_frames(
    name: str, mask: np.ndarray, seed: int, *, dynamic: bool, n_frames: int = 6, every: int = 40
) -> np.ndarray:
    """Return (T, H, W) frames of one ``name`` lake reset from ``seed``: 1 if static, else frame i at tick i*every."""
    truth = make_ground_truth(name, mask, 1, dynamic=dynamic)
    truth.reset(np.array([0]), np.array([seed]))
    frames = [truth.field[0].copy()]
    for _ in range(n_frames - 1 if dynamic else 0):
        for _ in range(every):
            truth.step()
        frames.append(truth.field[0].copy())
    return np.stack(frames)


def render_benchmark(
    frames: np.ndarray, mask: np.ndarray, path: str | Path, *, title: str, steps: Sequence[int] | None = None
) -> Path:
    """Write a PNG of (T, H, W) ``frames`` on ``mask`` (land grey), one panel per frame labelled by ``steps``."""
    frames = np.asarray(frames, dtype=float)
    if frames.ndim == 2:
        frames = frames[None]
    mask = np.asarray(getattr(mask, "mask", mask), dtype=bool)
    if frames.shape[1:] != mask.shape:
        raise ValueError(f"frames of shape {frames.shape[1:]} do not match the mask {mask.shape}")
    steps = list(range(len(frames))) if steps is None else list(steps)
    if len(steps) != len(frames):
        raise ValueError(f"{len(steps)} step labels for {len(frames)} frames")
    height, width = mask.shape
    panel = 3.2 * width / max(height, width), 3.2 * height / max(height, width)
    fig, axes = plt.subplots(1, len(frames), figsize=(panel[0] * len(frames) + 1.2, panel[1] + 0.9), squeeze=False)
    cmap = plt.get_cmap(COLORMAP).with_extremes(bad=LAND_COLOUR)
    for ax, frame, step in zip(axes[0], frames, steps):
        image = ax.imshow(np.ma.masked_where(~mask, frame), cmap=cmap, vmin=0.0, vmax=1.0, interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        if len(frames) > 1:
            ax.set_title(f"step {step}", fontsize=9)
    fig.suptitle(title)
    fig.colorbar(image, ax=axes[0].tolist(), fraction=0.046 / len(frames) ** 0.5, pad=0.02, label="importance")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path
