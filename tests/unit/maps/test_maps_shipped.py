"""Tests of the shipped Lake Ypacarai maps and of the authors' reference grid."""

from pathlib import Path

import numpy as np
import pytest

from distpatrol.maps import load_geojson, load_lake, load_text_grid
from distpatrol.maps.lake import largest_component_mask
from distpatrol.maps.loaders import SHIPPED_MAPS as MAPS

AUTHORS_GRID = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "ypacarai_57x60.txt"


def test_south_map_matches_paper_grid_size():
    """The default patrol area is about 57x60 cells with 2,000-2,400 water cells."""
    lake = load_lake("ypacarai_south")
    rows, cols = lake.shape
    assert abs(rows - 57) <= 6 and abs(cols - 60) <= 6
    assert 2000 <= lake.n_water <= 2400
    assert lake.cell_size_m == 80.0


@pytest.mark.parametrize("name", ["ypacarai", "ypacarai_south"])
def test_shipped_maps_are_single_lakes_with_land_edges(name):
    """Each shipped map is one 8-connected water body whose array edge is land."""
    mask = load_lake(name).mask
    assert not mask[0].any() and not mask[-1].any() and not mask[:, 0].any() and not mask[:, -1].any()
    np.testing.assert_array_equal(largest_component_mask(mask), mask)


def test_whole_lake_is_larger():
    """The whole lake holds the southern part and is several times its size."""
    whole, south = load_lake("ypacarai"), load_lake("ypacarai_south")
    assert whole.shape[0] > south.shape[0] and whole.shape[1] >= south.shape[1]
    assert whole.n_water > 3 * south.n_water


@pytest.mark.parametrize("name", ["ypacarai", "ypacarai_south"])
def test_shipped_text_grid_equals_fresh_rasterisation(name):
    """The committed .txt is exactly what the loader makes of the committed .geojson."""
    np.testing.assert_array_equal(
        load_text_grid(MAPS / f"{name}.txt").mask, load_geojson(MAPS / f"{name}.geojson").mask
    )


def test_geojson_declares_its_source():
    """The outlines say they are hand-drawn, not survey data."""
    for name in ("ypacarai", "ypacarai_south"):
        text = (MAPS / f"{name}.geojson").read_text(encoding="utf-8")
        assert "Hand-drawn" in text and "not survey data" in text


@pytest.mark.paper
def test_authors_grid_loads():
    """The authors' 57x60 grid loads with its 2,217 water cells."""
    if not AUTHORS_GRID.is_file():
        pytest.skip(f"{AUTHORS_GRID} is absent")
    lake = load_text_grid(AUTHORS_GRID)
    assert lake.shape == (57, 60)
    assert lake.n_water == 2217
