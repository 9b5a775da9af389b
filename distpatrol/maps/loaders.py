"""Reading and writing lake maps: text grids, PNG images, GeoJSON and named maps."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from distpatrol.maps.errors import MapError, read_map_text, require_file
from distpatrol.maps.geojson import load_geojson
from distpatrol.maps.lake import Lake
from distpatrol.maps.procedural import random_lake

MAP_SUFFIXES = (".txt", ".geojson", ".json", ".png")
"""Suffixes `load_lake` understands, in the order a bare map name tries them."""


def load_text_grid(path: str | os.PathLike, *, cell_size_m: float = 80.0, name: str | None = None) -> Lake:
    """Load a whitespace-separated grid of 0/1 values (1 = water); lines starting with ``#`` are comments.

    Every data row must hold the same number of values. Blank lines are skipped.
    Text grids carry no georeference, so the lake's origin is (0, 0).
    """
    rows: list[list[bool]] = []
    width = 0
    for number, line in enumerate(read_map_text(path).splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        tokens = stripped.split()
        if rows and len(tokens) != width:
            raise MapError(f"{path}, line {number}: expected {width} values, got {len(tokens)}")
        width = len(tokens)
        rows.append([_cell_value(token, path, number, column) for column, token in enumerate(tokens, start=1)])
    if not rows:
        raise MapError(f"{path}: empty map (no grid rows)")
    mask = np.array(rows, dtype=bool)
    if not mask.any():
        raise MapError(f"{path}: no water cells")
    return Lake(mask, cell_size_m=cell_size_m, name=name or Path(path).stem)


def save_text_grid(lake: Lake, path: str | os.PathLike, *, comment: str = "") -> None:
    """Write ``lake`` as a 0/1 text grid readable by `load_text_grid`, each ``comment`` line as a ``#`` header."""
    header = [f"# {line}".rstrip() for line in comment.splitlines()]
    header.append(f"# {lake.name}: {lake.shape[0]} x {lake.shape[1]} cells of {lake.cell_size_m:g} m, "
                  f"{lake.n_water} water cells (1 = water, 0 = land)")
    body = [" ".join("1" if wet else "0" for wet in row) for row in lake.mask.tolist()]
    Path(path).write_text("\n".join(header + body) + "\n", encoding="utf-8")


def load_png(
    path: str | os.PathLike, *, cell_size_m: float = 80.0, threshold: int = 128, name: str | None = None
) -> Lake:
    """Load an image, one pixel per cell: water is a pixel whose grey level is >= ``threshold``.

    Colour images are converted to grey with Pillow's ITU-R 601-2 luma transform and
    16-bit grey is scaled to 0..255; pixels with alpha 0 (fully transparent) are land
    whatever their colour.
    """
    from PIL import Image, UnidentifiedImageError

    if not 0 <= threshold <= 255:
        raise MapError(f"{path}: threshold must be within 0..255, got {threshold}")
    require_file(path)
    try:
        with Image.open(path) as image:
            image.load()
            if image.mode.startswith("I;16"):
                grey, alpha = np.asarray(image, dtype=np.float64) / 257.0, None
            elif image.mode in ("RGBA", "LA", "PA", "La", "RGBa") or "transparency" in image.info:
                grey_alpha = np.asarray(image.convert("LA"))
                grey, alpha = grey_alpha[..., 0], grey_alpha[..., 1]
            else:
                grey, alpha = np.asarray(image.convert("L")), None
    except (OSError, UnidentifiedImageError) as exc:
        raise MapError(f"{path}: cannot read image: {exc}") from exc
    mask = grey >= threshold
    if alpha is not None:
        mask &= alpha > 0
    if not mask.any():
        raise MapError(f"{path}: no water cells (no pixel reaches grey level {threshold})")
    return Lake(mask, cell_size_m=cell_size_m, name=name or Path(path).stem)


#: The lakes shipped in the package.
SHIPPED_MAPS = Path(__file__).resolve().parent / "lakes"


def map_dirs() -> list[Path]:
    """Directories searched for named maps: the package's lakes, then the user's ``./configs/maps``."""
    return [SHIPPED_MAPS, Path.cwd() / "configs" / "maps"]


def known_maps() -> list[str]:
    """Sorted names of the maps `load_lake` finds by bare name."""
    names = {
        entry.stem
        for folder in map_dirs()
        if folder.is_dir()
        for entry in folder.iterdir()
        if entry.is_file() and entry.suffix.lower() in MAP_SUFFIXES
    }
    return sorted(names)


def load_lake(spec: str, *, cell_size_m: float = 80.0) -> Lake:
    """Load a lake from a file path, a bare map name (see `known_maps`) or ``random:<seed>[:<H>x<W>]``.

    Files are read by suffix: ``.txt`` text grid, ``.png`` image, ``.geojson``/``.json`` GeoJSON.
    A bare name (no path separator, no suffix) tries each suffix of `MAP_SUFFIXES` in order in
    each of `map_dirs`, so a shipped ``.txt`` raster wins over the ``.geojson`` it was made from.
    """
    if spec.startswith("random:"):
        return _random_spec(spec, cell_size_m)
    path = Path(spec)
    if path.suffix == "" and os.sep not in spec and "/" not in spec:
        path = _resolve_name(spec)
    loader = {
        ".txt": load_text_grid,
        ".png": load_png,
        ".geojson": load_geojson,
        ".json": load_geojson,
    }.get(path.suffix.lower())
    if loader is None:
        raise MapError(f"{spec}: unsupported map suffix {path.suffix!r}; expected one of {', '.join(MAP_SUFFIXES)}")
    return loader(path, cell_size_m=cell_size_m)


def _resolve_name(name: str) -> Path:
    """The file behind a bare map name, or MapError listing the known names."""
    for folder in map_dirs():
        for suffix in MAP_SUFFIXES:
            candidate = folder / f"{name}{suffix}"
            if candidate.is_file():
                return candidate
    raise MapError(f"unknown map {name!r}; known maps: {', '.join(known_maps()) or '(none)'}")


def _random_spec(spec: str, cell_size_m: float) -> Lake:
    """Parse ``random:<seed>`` or ``random:<seed>:<H>x<W>`` and generate that lake."""
    parts = spec.split(":")
    try:
        seed = int(parts[1])
        if len(parts) == 2:
            shape = (32, 32)
        elif len(parts) == 3:
            height, width = parts[2].lower().split("x")
            shape = (int(height), int(width))
        else:
            raise ValueError(spec)
    except ValueError as exc:
        raise MapError(f"{spec}: expected 'random:<seed>' or 'random:<seed>:<H>x<W>'") from exc
    return dataclasses.replace(random_lake(seed, shape), cell_size_m=cell_size_m, name=spec)


def _cell_value(token: str, path: str | os.PathLike, line: int, column: int) -> bool:
    """Parse one grid token (0 or 1, also written as 0.0/1.0) into a water flag."""
    try:
        value = float(token)
    except ValueError:
        value = None
    if value not in (0.0, 1.0):
        raise MapError(f"{path}, line {line}: value {token!r} at column {column} is not 0 or 1")
    return value == 1.0
