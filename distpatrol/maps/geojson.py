"""GeoJSON polygons rasterised into a `Lake` by an even-odd test of every cell centre."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from distpatrol.maps.errors import MapError, read_map_text
from distpatrol.maps.lake import Lake

EARTH_RADIUS_M = 6_371_008.8
"""Mean Earth radius used by the local equirectangular projection."""

Polygon = list[np.ndarray]
"""One polygon as its rings, each an (N, 2) float array: the exterior first, then holes."""


def load_geojson(path: str | os.PathLike, *, cell_size_m: float = 80.0, name: str | None = None) -> Lake:
    """Rasterise the Polygon/MultiPolygon water areas of a GeoJSON file; holes are islands (land).

    The file may hold a FeatureCollection, a Feature, a GeometryCollection or a bare
    (Multi)Polygon. Coordinates are read as WGS84 lon/lat when the top-level ``crs``
    member names EPSG:4326 or CRS84, as projected metres when it names any other CRS,
    and, with no ``crs`` member, as lon/lat exactly when every |x| <= 180 and |y| <= 90
    (so metre coordinates that small need a ``crs``). Lon/lat is projected to metres with
    an equirectangular projection about the area centroid of the exterior rings, and
    ``origin`` is then in that local frame. A cell is water when its centre lies inside a
    polygon by the even-odd rule; a one-cell land margin surrounds the polygons' extent.
    """
    try:
        document = json.loads(read_map_text(path))
    except json.JSONDecodeError as exc:
        raise MapError(f"{path}, line {exc.lineno}: invalid JSON: {exc.msg}") from exc
    polygons = _polygons(document, path)
    if not polygons:
        raise MapError(f"{path}: no Polygon or MultiPolygon geometry")
    if _is_lon_lat(document, polygons):
        polygons = project_lon_lat(polygons)
    mask, origin = rasterise(polygons, cell_size_m)
    if not mask.any():
        raise MapError(f"{path}: no water cells (no cell centre of {cell_size_m:g} m lies inside a polygon)")
    return Lake(mask, cell_size_m=cell_size_m, name=name or Path(path).stem, origin=origin)


def rasterise(polygons: list[Polygon], cell_size_m: float) -> tuple[np.ndarray, tuple[float, float]]:
    """Water mask of polygons in metres, with a one-cell land margin, and its top-left corner."""
    if not cell_size_m > 0.0:
        raise MapError(f"cell_size_m must be positive, got {cell_size_m!r}")
    points = np.concatenate([ring for polygon in polygons for ring in polygon])
    x_min, y_min = points.min(axis=0)
    x_max, y_max = points.max(axis=0)
    cols = max(1, math.ceil((x_max - x_min) / cell_size_m)) + 2
    rows = max(1, math.ceil((y_max - y_min) / cell_size_m)) + 2
    origin = (float(x_min - cell_size_m), float(y_max + cell_size_m))
    x_centres = origin[0] + (np.arange(cols) + 0.5) * cell_size_m
    y_centres = origin[1] - (np.arange(rows) + 0.5) * cell_size_m
    water = np.zeros((rows, cols), dtype=bool)
    for polygon in polygons:
        inside = np.zeros((rows, cols), dtype=bool)
        for ring in polygon:
            inside ^= _crossings_odd(ring, x_centres, y_centres)
        water |= inside
    return water, origin


def project_lon_lat(polygons: list[Polygon]) -> list[Polygon]:
    """Polygons in lon/lat degrees mapped to local metres, equirectangular about their centroid."""
    lon0, lat0 = _centroid(polygons)
    scale = np.array([math.cos(math.radians(lat0)), 1.0]) * math.radians(1.0) * EARTH_RADIUS_M
    return [[(ring - (lon0, lat0)) * scale for ring in polygon] for polygon in polygons]


def _crossings_odd(ring: np.ndarray, x_centres: np.ndarray, y_centres: np.ndarray) -> np.ndarray:
    """(rows, cols) mask of cell centres that a rightward ray from them crosses ``ring`` an odd number of times."""
    odd = np.zeros((y_centres.size, x_centres.size), dtype=bool)
    for (x1, y1), (x2, y2) in zip(ring, np.roll(ring, -1, axis=0)):
        spans = (y1 > y_centres) != (y2 > y_centres)
        if not spans.any():
            continue
        rows = np.flatnonzero(spans)
        x_cross = x1 + (y_centres[rows] - y1) * (x2 - x1) / (y2 - y1)
        odd[rows] ^= x_centres[None, :] < x_cross[:, None]
    return odd


def _centroid(polygons: list[Polygon]) -> tuple[float, float]:
    """Area-weighted centroid of the exterior rings (vertex mean when they have no area)."""
    total, moment = 0.0, np.zeros(2)
    for polygon in polygons:
        ring = polygon[0]
        nxt = np.roll(ring, -1, axis=0)
        cross = ring[:, 0] * nxt[:, 1] - nxt[:, 0] * ring[:, 1]
        area = cross.sum() / 2.0
        if area != 0.0:
            centre = ((ring + nxt) * cross[:, None]).sum(axis=0) / (6.0 * area)
            total += abs(area)
            moment += abs(area) * centre
    if total == 0.0:
        return tuple(np.concatenate([polygon[0] for polygon in polygons]).mean(axis=0))
    return tuple(moment / total)


def _is_lon_lat(document: dict, polygons: list[Polygon]) -> bool:
    """Whether coordinates are WGS84 lon/lat, by the ``crs`` member or else by their range."""
    crs = document.get("crs")
    if isinstance(crs, dict):
        crs_name = str(crs.get("properties", {}).get("name", "")).upper()
        return "4326" in crs_name or "CRS84" in crs_name
    points = np.concatenate([ring for polygon in polygons for ring in polygon])
    return bool((np.abs(points[:, 0]) <= 180.0).all() and (np.abs(points[:, 1]) <= 90.0).all())


def _polygons(node: object, path: str | os.PathLike, where: str = "") -> list[Polygon]:
    """Every polygon in a GeoJSON object, rings as float arrays; MapError on malformed input."""
    if not isinstance(node, dict) or "type" not in node:
        raise MapError(f"{path}{where}: expected a GeoJSON object with a 'type'")
    kind = node["type"]
    if kind == "FeatureCollection":
        features = node.get("features")
        if not isinstance(features, list):
            raise MapError(f"{path}{where}: FeatureCollection without a 'features' list")
        return [p for i, feature in enumerate(features) for p in _polygons(feature, path, f", feature {i}")]
    if kind == "Feature":
        geometry = node.get("geometry")
        return [] if geometry is None else _polygons(geometry, path, where)
    if kind == "GeometryCollection":
        geometries = node.get("geometries", [])
        return [p for i, g in enumerate(geometries) for p in _polygons(g, path, f"{where}, geometry {i}")]
    if kind == "Polygon":
        return [_polygon(node.get("coordinates"), path, where)]
    if kind == "MultiPolygon":
        parts = node.get("coordinates")
        if not isinstance(parts, list):
            raise MapError(f"{path}{where}: MultiPolygon without a coordinates list")
        return [_polygon(part, path, f"{where}, polygon {i}") for i, part in enumerate(parts)]
    raise MapError(f"{path}{where}: geometry type {kind!r} is not Polygon or MultiPolygon")


def _polygon(rings: object, path: str | os.PathLike, where: str) -> Polygon:
    """One polygon's rings as (N, 2) float arrays, each with at least three distinct vertices."""
    if not isinstance(rings, list) or not rings:
        raise MapError(f"{path}{where}: a polygon needs a non-empty list of rings")
    arrays = []
    for i, ring in enumerate(rings):
        try:
            points = np.array([position[:2] for position in ring], dtype=float)
        except (TypeError, ValueError) as exc:
            raise MapError(f"{path}{where}, ring {i}: positions must be [x, y] number pairs") from exc
        if points.ndim != 2 or points.shape[1] != 2 or not np.isfinite(points).all():
            raise MapError(f"{path}{where}, ring {i}: positions must be finite [x, y] number pairs")
        if len(points) > 1 and (points[0] == points[-1]).all():
            points = points[:-1]
        if len(points) < 3:
            raise MapError(f"{path}{where}, ring {i}: a ring needs at least 3 distinct vertices")
        arrays.append(points)
    return arrays
