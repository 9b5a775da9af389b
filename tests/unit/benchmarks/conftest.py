"""Masks shared by the benchmark tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

AUTHORS_GRID = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "ypacarai_57x60.txt"


@pytest.fixture
def island_lake() -> np.ndarray:
    """A 20 x 26 elliptical lake with a 4 x 5 island in its middle and a land border."""
    rows, cols = np.mgrid[:20, :26]
    mask = ((rows - 9.5) / 9.0) ** 2 + ((cols - 12.5) / 12.0) ** 2 < 1.0
    mask[8:12, 11:16] = False
    return mask


@pytest.fixture
def ypacarai() -> np.ndarray:
    """The authors' 57 x 60 navigation grid of Lake Ypacarai (skipped when ../shared is absent)."""
    if not AUTHORS_GRID.exists():
        pytest.skip(f"authors' grid not found at {AUTHORS_GRID}")
    return np.loadtxt(AUTHORS_GRID).astype(bool)
