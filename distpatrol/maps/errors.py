"""The error raised for every unreadable or invalid map, and the file checks that raise it."""

from __future__ import annotations

import os
from pathlib import Path

from distpatrol.errors import InputError


class MapError(InputError):
    """A map file or map specification that cannot be turned into a lake."""


def require_file(path: str | os.PathLike) -> None:
    """Raise MapError naming ``path`` unless it is an existing file."""
    if not Path(path).is_file():
        raise MapError(f"{path}: no such map file")


def read_map_text(path: str | os.PathLike) -> str:
    """The UTF-8 text of a map file, or MapError naming the path when it cannot be read."""
    require_file(path)
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read map file: {exc}") from exc
