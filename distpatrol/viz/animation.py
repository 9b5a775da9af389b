"""Frames (uint8 RGB arrays) written as an animated GIF."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

#: Colours of the one palette every frame shares (a GIF allows 256).
COLOURS = 128


def write_gif(path: Path, frames: Sequence[np.ndarray], *, fps: float) -> Path:
    """An endlessly looping GIF of `frames` at `fps` frames per second.

    Every frame takes one palette, drawn from eight frames spread over the episode: the file is
    several times smaller than with a palette per frame, and a colour keeps its shade throughout.
    """
    picks = np.linspace(0, len(frames) - 1, min(8, len(frames))).astype(int)
    palette = Image.fromarray(np.concatenate([frames[i] for i in picks], axis=0)).quantize(colors=COLOURS)
    images = [Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0, optimize=True)
    return Path(path)
