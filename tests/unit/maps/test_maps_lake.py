"""Tests of the `Lake` dataclass: validation, read-only mask, properties, largest component."""

import numpy as np
import pytest

from distpatrol.maps import Lake, MapError


def test_mask_is_copied_bool_and_read_only():
    """The stored mask is a read-only boolean copy of the input."""
    source = np.array([[0, 1], [1, 1]])
    lake = Lake(source, name="tiny")
    assert lake.mask.dtype == bool
    assert not lake.mask.flags.writeable
    source[0, 0] = 1
    assert not lake.mask[0, 0]
    with pytest.raises(ValueError):
        lake.mask[0, 0] = True


def test_properties():
    """shape, n_water and row-major water_cells describe the mask."""
    lake = Lake(np.array([[0, 1, 1], [1, 0, 0]], dtype=bool))
    assert lake.shape == (2, 3)
    assert lake.n_water == 3
    np.testing.assert_array_equal(lake.water_cells, [[0, 1], [0, 2], [1, 0]])
    assert lake.water_cells.dtype.kind == "i"
    assert lake.cell_size_m == 80.0 and lake.name == "lake" and lake.origin == (0.0, 0.0)


def test_frozen():
    """Fields cannot be reassigned."""
    lake = Lake(np.ones((2, 2), dtype=bool))
    with pytest.raises(AttributeError):
        lake.name = "other"


@pytest.mark.parametrize("mask", [np.ones(4, dtype=bool), np.ones((2, 2, 2), dtype=bool)])
def test_rejects_non_2d(mask):
    """Masks that are not 2-D are refused."""
    with pytest.raises(MapError, match="2-D"):
        Lake(mask, name="odd")


def test_rejects_dry_mask_naming_the_lake():
    """A mask without water names the lake in the error."""
    with pytest.raises(MapError, match="dry_pond: no water cells"):
        Lake(np.zeros((3, 3), dtype=bool), name="dry_pond")


def test_rejects_bad_cell_size():
    """Cell size must be positive."""
    with pytest.raises(MapError, match="cell_size_m"):
        Lake(np.ones((2, 2), dtype=bool), cell_size_m=0.0)


def test_map_error_is_value_error():
    """MapError is a ValueError, so generic handlers still catch it."""
    assert issubclass(MapError, ValueError)


def test_largest_component_uses_8_connectivity():
    """Diagonal neighbours join; the largest component survives with the lake's metadata."""
    mask = np.array(
        [
            [1, 0, 0, 0, 1],
            [0, 1, 0, 0, 1],
            [0, 0, 1, 0, 0],
            [0, 0, 0, 0, 1],
        ],
        dtype=bool,
    )
    lake = Lake(mask, cell_size_m=10.0, name="diag", origin=(5.0, 6.0))
    kept = lake.largest_component()
    np.testing.assert_array_equal(kept.water_cells, [[0, 0], [1, 1], [2, 2]])
    assert (kept.cell_size_m, kept.name, kept.origin) == (10.0, "diag", (5.0, 6.0))


def test_largest_component_of_connected_lake_is_unchanged():
    """A single component is kept whole."""
    mask = np.zeros((5, 5), dtype=bool)
    mask[1:4, 1:4] = True
    mask[2, 2] = False
    np.testing.assert_array_equal(Lake(mask).largest_component().mask, mask)
