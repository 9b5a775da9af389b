"""Tests of `load_lake` dispatch: suffixes, bare names, random specs and errors."""

import json

import numpy as np
import pytest
from PIL import Image

from distpatrol.maps import Lake, MapError, known_maps, load_lake, random_lake, save_text_grid
from distpatrol.maps import loaders


@pytest.fixture
def map_dir(tmp_path, monkeypatch):
    """A temporary folder standing in for the shipped maps."""
    folder = tmp_path / "maps"
    folder.mkdir()
    monkeypatch.setattr(loaders, "map_dirs", lambda: [folder])
    return folder


def square_geojson(path):
    """Write a 5x5-cell metre square (80 m cells) as GeoJSON."""
    ring = [[1000, 1000], [1400, 1000], [1400, 1400], [1000, 1400], [1000, 1000]]
    path.write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))


def test_dispatch_by_suffix(tmp_path):
    """Each supported suffix reaches its loader."""
    mask = np.zeros((4, 4), dtype=bool)
    mask[1:3, 1:3] = True
    save_text_grid(Lake(mask), tmp_path / "a.txt")
    Image.fromarray(mask.astype(np.uint8) * 255).save(tmp_path / "a.png")
    square_geojson(tmp_path / "a.geojson")
    square_geojson(tmp_path / "b.json")
    assert load_lake(str(tmp_path / "a.txt")).n_water == 4
    assert load_lake(str(tmp_path / "a.png"), cell_size_m=10.0).cell_size_m == 10.0
    assert load_lake(str(tmp_path / "a.geojson")).n_water == 25
    assert load_lake(str(tmp_path / "b.json")).n_water == 25


def test_bare_name_prefers_text_grid(map_dir):
    """A bare name loads the .txt when both .txt and .geojson exist."""
    square_geojson(map_dir / "pond.geojson")
    assert load_lake("pond").n_water == 25
    save_text_grid(Lake(np.eye(3, dtype=bool), name="pond"), map_dir / "pond.txt")
    assert load_lake("pond").n_water == 3
    assert known_maps() == ["pond"]


def test_unknown_name_lists_known_maps(map_dir):
    """An unknown bare name lists the known names."""
    square_geojson(map_dir / "alpha.geojson")
    save_text_grid(Lake(np.eye(3, dtype=bool)), map_dir / "beta.txt")
    with pytest.raises(MapError, match=r"unknown map 'gamma'; known maps: alpha, beta"):
        load_lake("gamma")


def test_local_configs_maps_is_searched(tmp_path, monkeypatch):
    """``./configs/maps`` relative to the working directory is searched after the shipped maps."""
    folder = tmp_path / "configs" / "maps"
    folder.mkdir(parents=True)
    save_text_grid(Lake(np.eye(4, dtype=bool)), folder / "local_only.txt")
    monkeypatch.chdir(tmp_path)
    assert "local_only" in known_maps()
    assert load_lake("local_only").n_water == 4


def test_missing_file_names_path(tmp_path):
    """A path that does not exist is named in the error."""
    path = tmp_path / "nowhere.txt"
    with pytest.raises(MapError, match=f"{path.name}: no such map file"):
        load_lake(str(path))


def test_unsupported_suffix():
    """Unknown suffixes are refused with the supported list."""
    with pytest.raises(MapError, match=r"unsupported map suffix '.csv'"):
        load_lake("lake.csv")


def test_random_specs():
    """``random:<seed>`` and ``random:<seed>:<H>x<W>`` give procedural lakes."""
    lake = load_lake("random:7", cell_size_m=40.0)
    np.testing.assert_array_equal(lake.mask, random_lake(7).mask)
    assert lake.cell_size_m == 40.0 and lake.name == "random:7"
    assert load_lake("random:3:20x48").shape == (20, 48)


@pytest.mark.parametrize("spec", ["random:", "random:x", "random:1:20", "random:1:2x3x4", "random:1:20x30:5"])
def test_bad_random_specs(spec):
    """Malformed random specs are refused with the expected forms."""
    with pytest.raises(MapError, match="random:<seed>"):
        load_lake(spec)


def test_shipped_names_are_known():
    """The project's shipped maps are listed."""
    assert {"ypacarai", "ypacarai_south"} <= set(known_maps())
