"""Lake maps: the `Lake` grid, its loaders (text, PNG, GeoJSON, named maps) and random lakes."""

from distpatrol.maps.errors import MapError
from distpatrol.maps.geojson import load_geojson
from distpatrol.maps.lake import Lake
from distpatrol.maps.loaders import known_maps, load_lake, load_png, load_text_grid, save_text_grid
from distpatrol.maps.procedural import random_lake

__all__ = [
    "Lake",
    "MapError",
    "known_maps",
    "load_geojson",
    "load_lake",
    "load_png",
    "load_text_grid",
    "random_lake",
    "save_text_grid",
]
