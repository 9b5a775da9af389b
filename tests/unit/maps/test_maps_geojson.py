"""Tests of GeoJSON rasterisation: holes, lon/lat versus metres, margins, origin and errors."""

import json
import re

import numpy as np
import pytest

from distpatrol.maps import MapError, load_geojson

SQUARE = [[1000.0, 1000.0], [1800.0, 1000.0], [1800.0, 1800.0], [1000.0, 1800.0], [1000.0, 1000.0]]
HOLE = [[1300.0, 1300.0], [1500.0, 1300.0], [1500.0, 1500.0], [1300.0, 1500.0], [1300.0, 1300.0]]


def write(tmp_path, document, name="shape.geojson"):
    """Write ``document`` as JSON and return its path."""
    path = tmp_path / name
    path.write_text(json.dumps(document))
    return path


def polygon(*rings):
    """A GeoJSON Polygon geometry."""
    return {"type": "Polygon", "coordinates": [list(ring) for ring in rings]}


def test_metre_square_with_margin_and_origin(tmp_path):
    """An 800 m square at 100 m cells is 8x8 water inside a one-cell land margin."""
    lake = load_geojson(write(tmp_path, polygon(SQUARE)), cell_size_m=100.0)
    assert lake.shape == (10, 10)
    assert lake.n_water == 64
    assert not lake.mask[0].any() and not lake.mask[-1].any()
    assert not lake.mask[:, 0].any() and not lake.mask[:, -1].any()
    assert lake.origin == (900.0, 1900.0)
    assert lake.name == "shape"


def test_hole_becomes_an_island(tmp_path):
    """A polygon hole is land surrounded by water."""
    feature = {"type": "Feature", "properties": {"name": "holed"}, "geometry": polygon(SQUARE, HOLE)}
    lake = load_geojson(write(tmp_path, {"type": "FeatureCollection", "features": [feature]}), cell_size_m=100.0)
    assert lake.n_water == 64 - 4
    assert not lake.mask[4:6, 4:6].any()
    assert lake.mask[3, 3:7].all() and lake.mask[6, 3:7].all()


def test_multipolygon_unions_parts(tmp_path):
    """Each part of a MultiPolygon adds water."""
    shifted = [[x + 2000.0, y] for x, y in SQUARE]
    document = {"type": "MultiPolygon", "coordinates": [[SQUARE], [shifted]]}
    lake = load_geojson(write(tmp_path, document), cell_size_m=100.0)
    assert lake.n_water == 128
    assert lake.shape == (10, 30)


def test_lon_lat_and_metres_agree(tmp_path):
    """The same shape in lon/lat degrees and in metres rasterises to the same grid."""
    lat0 = -25.3
    metres_per_deg_lat = np.radians(1.0) * 6_371_008.8
    metres_per_deg_lon = metres_per_deg_lat * np.cos(np.radians(lat0))
    ring_m = np.array([[0, 0], [3000, 200], [3900, 2500], [1800, 4100], [-500, 2600]], dtype=float)
    ring_m -= ring_m.mean(axis=0)
    ring_deg = ring_m / (metres_per_deg_lon, metres_per_deg_lat) + (-57.35, lat0)
    offset = np.array([500_000.0, 7_200_000.0])
    lonlat = load_geojson(write(tmp_path, polygon(ring_deg.tolist()), "deg.geojson"))
    metres = load_geojson(write(tmp_path, polygon((ring_m + offset).tolist()), "m.geojson"))
    assert lonlat.shape == metres.shape
    disagree = np.count_nonzero(lonlat.mask != metres.mask)
    assert disagree <= 0.02 * metres.n_water
    assert metres.origin[0] > 100_000.0 and abs(lonlat.origin[0]) < 10_000.0


def test_crs_member_overrides_range_rule(tmp_path):
    """A projected ``crs`` makes small coordinates metres; CRS84 makes them degrees."""
    small = [[0, 0], [400, 0], [400, 400], [0, 400]]
    projected = dict(polygon(small), crs={"type": "name", "properties": {"name": "EPSG:32721"}})
    assert load_geojson(write(tmp_path, projected), cell_size_m=100.0).n_water == 16
    tiny = [[0, 0], [0.01, 0], [0.01, 0.01], [0, 0.01]]
    geographic = dict(polygon(tiny), crs={"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}})
    lake = load_geojson(write(tmp_path, geographic), cell_size_m=100.0)
    assert 100 <= lake.n_water <= 130


def test_matches_naive_point_in_polygon(tmp_path):
    """The vectorised even-odd test equals a per-cell ray-casting loop on a concave polygon."""
    ring = [[0, 0], [1000, 0], [1000, 1000], [500, 300], [0, 1000], [250, 500]]
    lake = load_geojson(write(tmp_path, polygon(ring)), cell_size_m=37.0)
    expected = np.zeros(lake.shape, dtype=bool)
    for r in range(lake.shape[0]):
        for c in range(lake.shape[1]):
            x = lake.origin[0] + (c + 0.5) * 37.0
            y = lake.origin[1] - (r + 0.5) * 37.0
            inside = False
            for (x1, y1), (x2, y2) in zip(ring, ring[1:] + ring[:1]):
                if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
                    inside = not inside
            expected[r, c] = inside
    np.testing.assert_array_equal(lake.mask, expected)


def test_invalid_json_names_file_and_line(tmp_path):
    """Broken JSON reports the file and line."""
    path = tmp_path / "bad.geojson"
    path.write_text('{\n  "type": "Polygon",\n  "coordinates": [[\n  oops\n]]}\n')
    with pytest.raises(MapError, match=rf"{re.escape(str(path))}, line 4: invalid JSON"):
        load_geojson(path)


def test_unsupported_geometry(tmp_path):
    """A non-polygon geometry is refused, naming the feature."""
    document = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": polygon(SQUARE)},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [0, 0]}},
    ]}
    with pytest.raises(MapError, match=r"feature 1: geometry type 'Point'"):
        load_geojson(write(tmp_path, document))


def test_degenerate_ring(tmp_path):
    """A ring with fewer than three vertices is refused."""
    with pytest.raises(MapError, match="ring 0: a ring needs at least 3"):
        load_geojson(write(tmp_path, polygon([[0, 0], [500, 500], [0, 0]])))


def test_no_polygons(tmp_path):
    """A collection without polygons names the file."""
    with pytest.raises(MapError, match="no Polygon or MultiPolygon"):
        load_geojson(write(tmp_path, {"type": "FeatureCollection", "features": []}))


def test_polygon_smaller_than_a_cell(tmp_path):
    """A polygon that covers no cell centre gives no water cells."""
    sliver = [[1000, 1000], [1010, 1000], [1010, 1010], [1000, 1010]]
    with pytest.raises(MapError, match="no water cells"):
        load_geojson(write(tmp_path, polygon(sliver)), cell_size_m=100.0)


def test_missing_file(tmp_path):
    """A missing file names the path."""
    with pytest.raises(MapError, match="absent.geojson: no such map file"):
        load_geojson(tmp_path / "absent.geojson")
