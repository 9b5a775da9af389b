"""Frames (uint8 RGB arrays) written as an animated GIF."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image


def write_gif(path: Path, frames: Sequence[np.ndarray], *, fps: float) -> Path:
    """An endlessly looping GIF of `frames` at `fps` frames per second."""
    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return Path(path)
