"""Fixtures of the environment tests."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def open_lake() -> np.ndarray:
    """A 20 x 24 rectangle of water with a land border."""
    mask = np.zeros((20, 24), dtype=bool)
    mask[1:-1, 1:-1] = True
    return mask
