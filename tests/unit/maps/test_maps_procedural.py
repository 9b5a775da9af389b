"""Tests of `random_lake`: determinism, connectivity, land edge, islands, speed and shape range."""

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from distpatrol.maps import MapError, random_lake


def components_8(mask):
    """Number of 8-connected True components, by plain BFS."""
    seen = np.zeros_like(mask)
    count = 0
    for start in zip(*np.nonzero(mask)):
        if seen[start]:
            continue
        count += 1
        seen[start] = True
        queue = deque([start])
        while queue:
            r, c = queue.popleft()
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    nr, nc = r + dr, c + dc
                    if 0 <= nr < mask.shape[0] and 0 <= nc < mask.shape[1] and mask[nr, nc] and not seen[nr, nc]:
                        seen[nr, nc] = True
                        queue.append((nr, nc))
    return count


def has_island(mask):
    """Whether some land is not 4-connected to the array edge (land enclosed by water)."""
    land = ~mask
    reached = np.zeros_like(land)
    queue = deque()
    for r in range(mask.shape[0]):
        for c in range(mask.shape[1]):
            if land[r, c] and (r in (0, mask.shape[0] - 1) or c in (0, mask.shape[1] - 1)):
                reached[r, c] = True
                queue.append((r, c))
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= nr < mask.shape[0] and 0 <= nc < mask.shape[1] and land[nr, nc] and not reached[nr, nc]:
                reached[nr, nc] = True
                queue.append((nr, nc))
    return bool((land & ~reached).any())


def check_lake(lake, shape):
    """The invariants every random lake satisfies."""
    mask = lake.mask
    assert lake.shape == shape
    assert not mask[0].any() and not mask[-1].any() and not mask[:, 0].any() and not mask[:, -1].any()
    assert components_8(mask) == 1
    assert lake.n_water >= min(30, (shape[0] - 2) * (shape[1] - 2) // 2)


def test_deterministic_under_seed():
    """Equal seeds give equal lakes; different seeds differ."""
    np.testing.assert_array_equal(random_lake(11).mask, random_lake(11).mask)
    assert not np.array_equal(random_lake(11).mask, random_lake(12).mask)


@pytest.mark.parametrize("seed", range(10))
def test_invariants_default_shape(seed):
    """Default lakes are single components with a land edge."""
    check_lake(random_lake(seed), (32, 32))


def test_some_seeds_have_islands():
    """Islands appear for some seeds, and forcing them works."""
    assert any(has_island(random_lake(seed).mask) for seed in range(20))
    assert has_island(random_lake(5, (40, 40), n_islands=3).mask)


def test_water_fraction_is_respected_roughly():
    """A high target fraction gives more water than a low one."""
    wet = np.mean([random_lake(s, n_islands=0, water_fraction=(0.8, 0.8)).n_water for s in range(10)])
    dry = np.mean([random_lake(s, n_islands=0, water_fraction=(0.3, 0.3)).n_water for s in range(10)])
    assert wet > dry


@pytest.mark.parametrize("shape", [(7, 20), (20, 5)])
def test_rejects_tiny_shapes(shape):
    """Shapes below 8x8 are refused."""
    with pytest.raises(MapError, match="at least 8x8"):
        random_lake(0, shape)


def test_rejects_bad_fraction():
    """Water fractions outside (0, 1) are refused."""
    with pytest.raises(MapError, match="water_fraction"):
        random_lake(0, water_fraction=(0.5, 1.2))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    rows=st.integers(min_value=8, max_value=128),
    cols=st.integers(min_value=8, max_value=128),
)
def test_invariants_over_seeds_and_shapes(seed, rows, cols):
    """Every seed and shape from 8x8 to 128x128 gives a valid, reproducible lake."""
    lake = random_lake(seed, (rows, cols))
    check_lake(lake, (rows, cols))
    np.testing.assert_array_equal(lake.mask, random_lake(seed, (rows, cols)).mask)


def test_gives_up_on_settings_leaving_too_little_water():
    """Settings that cannot reach the minimum water raise instead of looping forever."""
    with pytest.raises(MapError, match="no draw in"):
        random_lake(0, (8, 8), water_fraction=(0.01, 0.01))


def test_rejects_negative_seed():
    """Seeds must be non-negative, as numpy's generator requires."""
    with pytest.raises(MapError, match="seed"):
        random_lake(-1)
